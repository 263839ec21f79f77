"""pbjax.viz."""
