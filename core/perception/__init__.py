"""Snapshot perception: fused cloud, table plane, skeleton, crossings, 100 particles."""
