"""The one exception type for bad input anywhere in sdcp (the CLI prints it as one line)."""


class InputError(ValueError):
    """Malformed or inconsistent user input: a file, an array, a parameter. The message names it."""


class ClaimWarning(UserWarning):
    """A use that rests on the user's word, not on recorded data (e.g. a hand-written bound without
    its horizon). The CLI prints it as one line `sdcp: warning: ...`."""
