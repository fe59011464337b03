"""Two error types: bad input (:class:`InputError`) and a failed computation
(:class:`SolverError`), each naming the file, row and field it concerns.

The CLI reports the first as bad input (exit status 2), the second as a failure of the
computation (exit status 1); both as one line.
"""

from __future__ import annotations


class _Located:
    """Message composition shared by the error types: ``file: row R: field 'F': reason``."""

    def _locate(self, message, file, row, field):
        self.file = None if file is None else str(file)
        self.row = row
        self.field = field
        self.reason = message
        return self._compose()

    def _compose(self) -> str:
        parts = []
        if self.file is not None:
            parts.append(self.file)
        if self.row is not None:
            parts.append(f"row {self.row}")
        if self.field is not None:
            parts.append(f"field '{self.field}'")
        where = ": ".join(parts)
        return f"{where}: {self.reason}" if where else self.reason

    def __reduce__(self):
        # keep file, row and field across processes (joblib workers)
        return (_rebuild, (type(self), self.reason, self.file, self.row, self.field))


def _rebuild(cls, reason, file, row, field):
    return cls(reason, file=file, row=row, field=field)


class InputError(_Located, ValueError):
    """Bad user input: a file, argument or table value that cannot be used.

    The message names where the problem is (``file``, ``row``, ``field``) so the CLI can print
    it as one line and exit with status 2.

    Parameters
    ----------
    message : str
        What is wrong and what was expected.
    file : str, optional
        The file (or argument/table name) the value came from.
    row : int, optional
        Where in that file: for a text file (CSV) its line number, 1-based, the header's line
        included (what a text editor shows; a spreadsheet's row for a file without comments,
        see :mod:`physics.io`); for a table in memory, the 1-based row position.
    field : str, optional
        The column or argument name.
    """

    def __init__(self, message: str, *, file=None, row=None, field=None):
        super().__init__(self._locate(message, file, row, field))


class SolverError(_Located, RuntimeError):
    """A computation that failed on valid input: no steady state found, a time step diverged.

    Not bad input (:class:`InputError`): the inputs were valid but the solver found no
    solution there (a wheelset climbing its flange, an axle that cannot hold its creep
    target, an integration that diverged). The CLI prints it as one line and exits with
    status 1. Same arguments as :class:`InputError` (``file``, ``row``, ``field`` locate the
    condition that failed).

    References
    ----------
    PyBaMM, ``pybamm/expression_tree/exceptions.py`` (``SolverError``), the model followed.
    """

    def __init__(self, message: str, *, file=None, row=None, field=None):
        super().__init__(self._locate(message, file, row, field))


def check_finite(name: str, value, *, file=None):
    """Raise :class:`InputError` naming ``name`` (and the first bad index) if not all finite."""
    import numpy as np

    arr = np.asarray(value, dtype=float)
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = int(np.flatnonzero(bad.ravel())[0])
        row = idx + 1 if arr.ndim else None
        raise InputError(f"must be finite, got {arr.ravel()[idx]!r}", file=file, row=row,
                         field=name)
    return arr


def check_non_negative(name: str, value, *, file=None):
    """Raise :class:`InputError` if any element is negative or not finite."""
    import numpy as np

    arr = check_finite(name, value, file=file)
    bad = arr < 0
    if bad.any():
        idx = int(np.flatnonzero(bad.ravel())[0])
        row = idx + 1 if arr.ndim else None
        raise InputError(f"must be >= 0, got {arr.ravel()[idx]!r}", file=file, row=row,
                         field=name)
    return arr
