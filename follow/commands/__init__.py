"""One module per `follow` subcommand (see follow/cli.py)."""
