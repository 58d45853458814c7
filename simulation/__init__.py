"""Tools that make data: the marker renderer, golden sets, the thesis world."""
