"""The one exception type for mistakes a user can fix (bad files, flags, paths)."""


class UserError(Exception):
    """A user's mistake: the CLI prints it as one line on stderr and exits with status 2.

    The message names the file, element or flag at fault, e.g. ``harbor.json: obstacle 'pier': polygon intersects itself``.
    """
