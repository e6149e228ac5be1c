"""``python -m doa`` runs the command line."""

from doa.cli.app import main

main()
