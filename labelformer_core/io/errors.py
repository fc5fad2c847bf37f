"""The one exception type of the data layer."""

from __future__ import annotations


class AV2FormatError(ValueError):
    """A file of an AV2 log is missing, unreadable or invalid. ``path`` names the file, ``problem`` what is wrong."""

    def __init__(self, path: str, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = path
        self.problem = problem

    def __reduce__(self):  # picklable, so it crosses Ray process boundaries intact
        return (AV2FormatError, (self.path, self.problem))
