"""What a transfer is: parameter pytrees, the validated `Scenario`, relative orbits, presets, the
TOML file and its keys.
"""
