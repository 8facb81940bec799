"""The one error type of bad scenario input."""

from __future__ import annotations


class ScenarioError(ValueError):
    """Bad scenario input: the message names the file (or the option) and the field."""

    def __init__(self, source: str, field: str, message: str):
        self.source, self.field, self.message = source, field, message
        super().__init__(f"{source}: {field}: {message}" if field else f"{source}: {message}")

    def __reduce__(self):
        # pickled by its three parts (the message alone cannot rebuild it): a Dask worker's error reaches the driver whole
        return (type(self), (self.source, self.field, self.message))
