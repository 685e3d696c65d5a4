"""ACT policies on particles or wrist-camera pixels: model, training, evaluation."""
