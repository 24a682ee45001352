"""The pipeline's one exception for unusable point-cloud input (the service maps it to a 4xx)."""

from __future__ import annotations


class InvalidPointCloud(ValueError):
    """A point cloud the pipeline cannot register: wrong shape or dtype, NaN/inf, too few points,
    or too small in extent to form the superpoint pyramid.

    The message reads ``"<field>: <problem>; allowed: <allowed>"``; the three parts are kept as
    attributes so the HTTP service can report them separately. The constructor keeps ValueError's
    single-message signature so the exception survives pickling across worker processes.
    """

    def __init__(
        self,
        message: str,
        *,
        field: str | None = None,
        problem: str | None = None,
        allowed: str | None = None,
    ) -> None:
        super().__init__(message)
        self.field = field
        self.problem = problem
        self.allowed = allowed

    @classmethod
    def build(cls, field: str, problem: str, allowed: str) -> InvalidPointCloud:
        """Compose the standard message from its parts."""
        return cls(
            f"{field}: {problem}; allowed: {allowed}", field=field, problem=problem, allowed=allowed
        )
