"""``python -m hafpipe`` = the ``hafpipe`` command."""
from .cli import main

main()
