"""Demo store, teleop/snapshot import, revisions and dataset exports."""
