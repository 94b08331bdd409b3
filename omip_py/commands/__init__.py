"""Sub-commands of the omip-py command line."""
