"""The `follow` command line: thin dispatch to services, experiments and tools."""
