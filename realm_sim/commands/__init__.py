"""Sub-commands of `realm-sim`; each module here is one command (see `realm_sim.cli`)."""
