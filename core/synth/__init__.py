"""Synthetic teleoperation dataset generator (knots, renders, scripted operator)."""
