"""Graph-level nodes that serve every run whatever its world: the recorder and the Foxglove relay."""
