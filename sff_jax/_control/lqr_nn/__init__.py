"""The chapter-8 controller: nominal LQR with an online NN identifier and costate networks."""
