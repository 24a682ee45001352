"""The point-cloud error hierarchy: every refusal of input names a field, a problem and what is
allowed.

    PointCloudError              base (a ValueError); caught by the CLI, batch and the service
      PointCloudFormatError      malformed file content (ugp_core.io readers)
      InvalidPointCloud          a decoded cloud the pipeline cannot register (ugp_core.pipeline)

Each layer raises only for its own limits; the service turns any of them into a 422 with the same
three parts. Nothing else is caught as bad input, so an internal bug stays a logged 500.
"""

from __future__ import annotations

from typing import Self


class PointCloudError(ValueError):
    """Input that cannot be used. The message reads ``"<field>: <problem>; allowed: <allowed>"``;
    the parts are kept as attributes. The constructor keeps ValueError's single-message signature
    so the exception survives pickling and re-raising across processes (Ray, pools)."""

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
    def build(cls, field: str, problem: str, allowed: str) -> Self:
        """Compose the standard message from its parts."""
        return cls(
            f"{field}: {problem}; allowed: {allowed}", field=field, problem=problem, allowed=allowed
        )


class PointCloudFormatError(PointCloudError):
    """Malformed point-cloud content (never raised for a missing file: that is FileNotFoundError).

    The message reads ``"<source>: <problem>; expected <expected>"`` where source is the path, the
    caller-given name, or ``"<bytes>"``; `source` and `expected` are the base's field and allowed.
    """

    @classmethod
    def build(cls, field: str, problem: str, allowed: str) -> Self:
        return cls(
            f"{field}: {problem}; expected {allowed}", field=field, problem=problem, allowed=allowed
        )

    @property
    def source(self) -> str | None:
        return self.field

    @property
    def expected(self) -> str | None:
        return self.allowed
