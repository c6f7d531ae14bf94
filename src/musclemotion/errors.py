"""The one exception type the library raises for bad input, and the warning type.

Every problem with an input file is reported as ``FILE:LINE: message`` so that the
command line can print it on one line and exit with status 2.
"""

from __future__ import annotations

from dataclasses import dataclass
from os import PathLike


def locate(message: str, file: str | None, line: int | None) -> str:
    """``FILE:LINE: message``, leaving out the parts that are unknown."""
    if file is None:
        return message
    if line is None:
        return f"{file}: {message}"
    return f"{file}:{line}: {message}"


class MusclemotionError(Exception):
    """Bad input or an impossible request.

    Attributes:
        file: path of the offending file as given by the caller (``"<string>"`` for text
            parsed from memory, ``None`` when no file is involved).
        line: 1-based line number in that file, or ``None`` when the problem is not tied
            to one line (an empty file, a missing section at end of file).
        message: what is wrong, without the location.
    """

    def __init__(self, message: str, file: str | PathLike[str] | None = None,
                 line: int | None = None) -> None:
        self.file = None if file is None else str(file)
        self.line = line
        self.message = message
        super().__init__(self.one_line())

    def one_line(self) -> str:
        """The error as ``FILE:LINE: message`` (location parts omitted when unknown)."""
        return locate(self.message, self.file, self.line)


@dataclass(frozen=True)
class InputWarning:
    """Something odd in an input that is kept, not rejected (e.g. motion beyond limits).

    ``file`` and ``line`` locate it like :class:`MusclemotionError`.
    """

    message: str
    file: str | None = None
    line: int | None = None

    def __str__(self) -> str:
        return locate(self.message, self.file, self.line)
