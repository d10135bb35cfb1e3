"""Errors that reach the user.

Every error a user can cause (bad recipe, bad results file, bad dataset) is a
:class:`LightlabError`. The CLI prints it without a traceback and exits with
code 2. The message always says *where* (file, YAML path or line), *what was
expected* and *what was found*.
"""

from __future__ import annotations

from dataclasses import dataclass

USER_ERROR_EXIT_CODE = 2


@dataclass
class Problem:
    """One located problem: ``file``, then ``where`` (YAML path like
    ``objects[2].material.roughness`` or ``line 17``), then the message."""

    message: str
    file: str | None = None
    where: str | None = None
    expected: str | None = None
    found: str | None = None

    def format(self) -> str:
        loc = ""
        if self.file:
            loc = str(self.file)
        if self.where:
            loc = f"{loc}: {self.where}" if loc else self.where
        text = f"{loc}: {self.message}" if loc else self.message
        if self.expected is not None:
            text += f"\n    expected: {self.expected}"
        if self.found is not None:
            text += f"\n    found:    {self.found}"
        return text


class LightlabError(Exception):
    """A user-facing error holding one or more :class:`Problem` entries."""

    def __init__(self, problems: "list[Problem] | Problem | str", *, file: str | None = None,
                 where: str | None = None, expected: str | None = None, found: str | None = None):
        if isinstance(problems, str):
            problems = [Problem(problems, file=file, where=where, expected=expected, found=found)]
        elif isinstance(problems, Problem):
            problems = [problems]
        self.problems: list[Problem] = list(problems)
        super().__init__(self.format())

    def format(self) -> str:
        if len(self.problems) == 1:
            return self.problems[0].format()
        lines = [f"{len(self.problems)} problems:"]
        lines += ["  - " + p.format().replace("\n", "\n    ") for p in self.problems]
        return "\n".join(lines)


class RecipeError(LightlabError):
    """The recipe YAML is invalid (raised before anything is rendered or written)."""


class DatasetError(LightlabError):
    """A BOP dataset on disk is missing files or is inconsistent."""


class ResultsFileError(LightlabError):
    """A BOP results CSV is malformed."""


class CalibrationError(LightlabError):
    """An achieved light level is off its target by more than the tolerance."""
