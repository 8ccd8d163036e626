"""The simulated testbed: bladder plant, shared world state, synthetic RGB-D cameras."""
