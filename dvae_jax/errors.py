"""The one exception type for bad user input (configs, files, flags)."""


class ConfigError(ValueError):
    """A config or input that cannot work; ``main`` prints it without a traceback.

    Raised before anything is compiled or trained, with a message that says what is wrong
    and what would be accepted.
    """
