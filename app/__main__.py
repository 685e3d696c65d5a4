"""`python -m app` runs the `ropetwin` command line."""

from app.cli import main

main()
