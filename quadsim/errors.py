"""The one error type of bad scenario input."""

from __future__ import annotations


class ScenarioError(ValueError):
    """Bad scenario input: the message names the file (or the option) and the field."""

    def __init__(self, source: str, field: str, message: str):
        self.source, self.field, self.message = source, field, message
        super().__init__(f"{source}: {field}: {message}" if field else f"{source}: {message}")
