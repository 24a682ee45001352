"""The single exception type for malformed point-cloud input."""

from __future__ import annotations


class PointCloudFormatError(ValueError):
    """Malformed point-cloud content (never raised for a missing file: that is FileNotFoundError).

    The message always reads ``"<source>: <problem>; expected <expected>"`` where source is the
    path, the caller-given name, or ``"<bytes>"``. The three parts are kept as attributes so
    callers (the HTTP service) can report them separately. The constructor keeps ValueError's
    single-message signature so the exception survives pickling and re-raising across processes.
    """

    def __init__(
        self,
        message: str,
        *,
        source: str | None = None,
        problem: str | None = None,
        expected: str | None = None,
    ) -> None:
        super().__init__(message)
        self.source = source
        self.problem = problem
        self.expected = expected

    @classmethod
    def build(cls, source: str, problem: str, expected: str) -> PointCloudFormatError:
        """Compose the standard message from its parts."""
        return cls(
            f"{source}: {problem}; expected {expected}",
            source=source,
            problem=problem,
            expected=expected,
        )
