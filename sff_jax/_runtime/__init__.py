"""The process around the numerics: XLA flags, the compilation cache, the machine's memory."""
