"""`python -m rolecast.cli`, how the team launcher starts its children."""

from rolecast.cli import main

main()
