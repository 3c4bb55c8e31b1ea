"""The error a command raises for bad command-line input or a bad input file: `nwps` (companion.cli)
prints its message after the command's name and exits 2. Its own module so that the commands
outside the shell (sim's, bench's) raise it without importing the CLI."""


class UsageError(Exception):
    """Bad command-line input or input file; the message is shown as it is."""
