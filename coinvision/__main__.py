"""``python -m coinvision`` runs the command line."""

from coinvision.cli import main_entry

main_entry()
