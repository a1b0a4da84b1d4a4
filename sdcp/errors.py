"""The one exception type for bad input anywhere in sdcp (the CLI prints it as one line)."""


class InputError(ValueError):
    """Malformed or inconsistent user input: a file, an array, a parameter. The message names it."""
