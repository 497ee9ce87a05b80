"""The one error type every reader raises for bad input."""


class ScanFormatError(ValueError):
    """A scan file could not be read; the message names the file and the line or element.

    Attributes
    ----------
    path : str
    line : int or None
        1-based line number for text formats, None when not applicable.
    """

    def __init__(self, path, message, line=None):
        self.path = str(path)
        self.line = line
        where = f"{self.path}, line {line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")
