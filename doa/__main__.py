"""``python -m doa`` runs the command line."""

from .cli import main

main()
