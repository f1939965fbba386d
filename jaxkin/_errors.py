"""The one exception type jaxkin raises for bad input."""


class JaxkinError(ValueError):
    """Bad input to a jaxkin function.

    Raised on the host, before tracing, with a message that names the argument,
    what came in and what was expected.
    """
