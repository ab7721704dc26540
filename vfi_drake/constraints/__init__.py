"""constraints layer."""
