"""The root error type for bad user input (files, arguments, calibration).

Every package except ``detection`` (which stands alone) raises ``InputError``
or a subclass for problems the user can fix; the CLI turns it into one line on
stderr and exit code 2. Programming errors stay ordinary exceptions.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input named precisely: file, row and field where there is one."""


def located(message: str, *, path: object = None, row: int | None = None, field: str | None = None) -> InputError:
    """Build an ``InputError`` whose text starts with ``path:row: field``.

    >>> str(located("must be finite, got nan", path="d.csv", row=4, field="cx"))
    'd.csv:4: field cx: must be finite, got nan'
    """
    parts = []
    if path is not None:
        parts.append(str(path) + (f":{row}" if row is not None else ""))
    elif row is not None:
        parts.append(f"row {row}")
    head = ": ".join(parts)
    body = f"field {field}: {message}" if field else message
    return InputError(f"{head}: {body}" if head else body)
