"""The one exception type that stages turn into a one-line message and a non-zero exit."""


class KtError(Exception):
    """An input problem the user can fix: bad params, a missing or corrupt artifact."""
