"""pbjax.eval."""
