"""The hardware service."""
