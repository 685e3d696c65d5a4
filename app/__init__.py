"""ropetwin application layer: the command line, the viser/FastAPI server and the UI panels."""
