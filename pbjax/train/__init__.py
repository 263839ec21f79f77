"""pbjax.train."""
