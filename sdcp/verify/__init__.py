"""Reachability: build hybrid-automaton problems, run the C++ engine, bound its gap from below."""
