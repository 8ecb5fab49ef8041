"""The root error of ``detection``: bad models, images, video files or arguments.

``detection`` stands alone (it imports nothing else of swarmtrack), so it has its own
root error. It is a ``ValueError`` so that callers that catch user errors broadly
still see it; the CLI prints its text as one line and exits with code 2.
"""

from __future__ import annotations


class DetectionError(ValueError):
    """A problem the user can fix, named precisely (file, argument, shapes), on one line."""


def one_line(text: object) -> str:
    """Collapse an exception message (onnxruntime's span several lines) to one line.

    >>> one_line("bad\\n  model:  x")
    'bad model: x'
    """
    return " ".join(str(text).split())
