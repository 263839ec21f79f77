"""pbjax.nets."""
