"""HTTP routes, thin: each delegates to the service objects."""
