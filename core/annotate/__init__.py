"""Corrections of a demo's rope: the edit vocabulary, lifting over strands, applying a correction.

`edit` (EditableSkeleton, EditError: flip, move, insert, delete, repair), `lift`
(lift_over_strands), `apply` (particles_from_skeleton, current_skeleton, apply_edits). The app's
inspector and REST call these; a script can correct a demo without the app
(examples/annotate_apply_correction.py).
"""
