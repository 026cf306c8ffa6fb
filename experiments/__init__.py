"""Reproductions of the thesis's experiments, each a `follow experiment` subcommand."""
