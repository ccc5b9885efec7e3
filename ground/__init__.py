"""ground package."""
