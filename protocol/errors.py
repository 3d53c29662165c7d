"""One exception tree for everything the protocol can refuse.

::

    ProtocolError                 root; ``code`` is the wire Error code to answer with
     ├── DecodeError              bytes are not a well-formed message ("bad_message")
     │    ├── ValidationFailed    well-formed, but a field is invalid ("bad_field")
     │    └── SizeLimitExceeded   a frame or container is over a limit ("too_large")
     ├── VersionMismatch          the peer speaks another protocol version ("version")
     ├── StateError               a message or call not allowed in this state ("state")
     └── IntegrityError           the downloaded database fails its size or SHA-256 check

Every error carries ``field``: the dotted path of the offending field
(``"params[2]"``, ``"placement.heading"``) or ``""`` when no single field is
to blame.  ``str(error)`` always starts with that path, so a log line or an
:class:`~protocol.messages.Error` reply built from it names the field.
"""

from __future__ import annotations

from typing import ClassVar

__all__ = [
    "DecodeError",
    "IntegrityError",
    "ProtocolError",
    "SizeLimitExceeded",
    "StateError",
    "ValidationFailed",
    "VersionMismatch",
]


class ProtocolError(Exception):
    """Root of every protocol error.

    ``field`` names the offending field (dotted path, ``""`` if none); ``code``
    is the wire error code a peer should be told (see ``messages.ERROR_CODES``).
    """

    code: ClassVar[str] = "bad_message"

    def __init__(self, message: str, field: str = "") -> None:
        # Prefix the field so every rendering of the error names it.
        super().__init__(f"{field}: {message}" if field else message)
        self.field = field
        self.reason = message


class DecodeError(ProtocolError):
    """The bytes are not a well-formed message (garbage, truncated, unknown tag)."""

    code: ClassVar[str] = "bad_message"


class ValidationFailed(DecodeError):
    """The message is well-formed but a field's value is invalid."""

    code: ClassVar[str] = "bad_field"

    def __init__(self, message: str, field: str) -> None:
        super().__init__(message, field)


class SizeLimitExceeded(DecodeError):
    """A frame, string, array or chunk is larger than the protocol allows."""

    code: ClassVar[str] = "too_large"


class VersionMismatch(ProtocolError):
    """The peer announced a protocol version this side does not speak."""

    code: ClassVar[str] = "version"

    def __init__(self, message: str, field: str = "version", peer: int | None = None) -> None:
        super().__init__(message, field)
        #: The version the peer announced, when known.
        self.peer = peer


class StateError(ProtocolError):
    """A message arrived, or a method was called, in a state that does not allow it."""

    code: ClassVar[str] = "state"


class IntegrityError(ProtocolError):
    """The received database does not match the size or SHA-256 the server announced."""

    code: ClassVar[str] = "bad_message"
