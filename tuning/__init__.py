"""Offline gain search (PSO, with DE and GA as comparators), cost functions, metrics and C header export."""
