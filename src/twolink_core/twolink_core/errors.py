"""Exceptions raised by the core; messages always name the field and the value."""


class ParameterError(ValueError):
    """A configuration value is invalid; the message names the field and the value."""

    def __init__(self, field: str, value: object, reason: str) -> None:
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f'{field}={value!r}: {reason}')


class UnreachableError(ValueError):
    """A Cartesian target is outside the arm's annular workspace."""


class InputError(ValueError):
    """An inbound message or sample failed validation; the text names the field."""


class StartupError(InputError):
    """A node cannot start (a device refused the handshake, a port cannot be opened):
    one line and exit status 2, like a bad parameter."""
