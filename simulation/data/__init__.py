"""Making data: the marker renderer, the golden sets, the chapter-8 scenarios and trajectories."""
