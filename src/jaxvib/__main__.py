"""``python -m jaxvib ...`` runs the command line, as the ``jaxvib`` script does."""

from jaxvib.cli import main

main()
