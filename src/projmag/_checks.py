"""Argument checks shared by the API's entry points: real numbers where floats are meant,
and shapes that broadcast only the way the caller meant.

``numpy.asarray(x, dtype=float)`` silently drops the imaginary part of complex input,
reads ``True`` as 1.0 and may turn object arrays into anything; and broadcasting a (N, 1)
array against a (N,) one yields an (N, N) result instead of an error. These helpers refuse
all of that with a ``ValueError`` that names the argument.
"""

import numpy as np

#: dtype kinds accepted as real numbers: signed and unsigned integers, floats.
_REAL_KINDS = frozenset("iuf")


def as_float_array(name, value, *, shape=None, trailing=None):
    """``value`` as a float64 array, refusing what is not real numbers.

    Parameters
    ----------
    name : str
        The argument's name, for messages.
    value : array_like
        Integers or floats (any shape unless ``shape``/``trailing`` say otherwise).
    shape : tuple of int, optional
        The exact shape required (``()`` for a scalar).
    trailing : tuple of int, optional
        The required last dimensions, e.g. ``(3,)`` for vectors shaped (..., 3).

    Returns
    -------
    numpy.ndarray
        float64, same shape as ``value``.

    Raises
    ------
    ValueError
        Complex, boolean, object, text or date values, or the wrong shape; the message
        names ``name`` and what was found.

    Examples
    --------
    >>> as_float_array("yaw", [0, 1.5])
    array([0. , 1.5])
    >>> as_float_array("yaw", [1 + 2j])
    Traceback (most recent call last):
    ...
    ValueError: yaw: expected real numbers, found complex128 values
    """
    arr = np.asarray(value)
    if arr.dtype.kind not in _REAL_KINDS:
        found = {"b": "boolean", "O": "Python object", "U": "text", "S": "bytes"}.get(
            arr.dtype.kind, str(arr.dtype))
        if arr.dtype.kind == "c":
            found = str(arr.dtype)
        raise ValueError(f"{name}: expected real numbers, found {found} values")
    arr = arr.astype(float, copy=False)
    if shape is not None and arr.shape != tuple(shape):
        raise ValueError(f"{name}: expected shape {tuple(shape)}, got {arr.shape}")
    if trailing is not None and arr.shape[arr.ndim - len(trailing):] != tuple(trailing):
        dims = ", ".join(str(d) for d in trailing)
        raise ValueError(f"{name}: expected shape (..., {dims}), got {arr.shape}")
    return arr


def broadcast_shape(**shapes):
    """The common shape of arguments that must agree, refusing a broadcast that surprises.

    numpy pads the shorter shape with 1s on the left, so (N,) against (N, 1) becomes an
    (N, N) grid instead of an error. Refused: two shapes of different lengths whose common
    shape is neither of them. Allowed: a scalar or a shape that fits into the other
    ((N,) with (M, N)), and a deliberate grid of equal-length shapes with explicit 1s
    ((1, N) with (N, 1)).

    Parameters
    ----------
    **shapes : tuple of int
        ``name=shape`` per argument (for a vector argument, its leading shape).

    Returns
    -------
    tuple of int
        The common shape.

    Raises
    ------
    ValueError
        Naming the two arguments whose shapes do not fit.

    Examples
    --------
    >>> broadcast_shape(m_body=(5,), yaw=())
    (5,)
    >>> broadcast_shape(m_body=(5,), yaw=(5, 1))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: yaw: shape (5, 1) does not match m_body's (5,) (broadcasting would give (5, 5))...
    """
    names = list(shapes)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            sa, sb = tuple(shapes[a]), tuple(shapes[b])
            try:
                common = np.broadcast_shapes(sa, sb)
            except ValueError:
                common = None
            if common is None or (common not in (sa, sb) and len(sa) != len(sb)):
                grows = "" if common is None else f" (broadcasting would give {common})"
                raise ValueError(f"{b}: shape {sb} does not match {a}'s {sa}{grows}; expected "
                                 "the same shape, a scalar, or explicit axes of length 1 for "
                                 "a grid")
    return np.broadcast_shapes(*shapes.values())


#: Rows computed at a time by :func:`in_row_chunks`: a long record's temporaries stay this
#: many rows long instead of growing with the record.
CHUNK_ROWS = 65536


def row_chunks(n, rows=None):
    """Slices covering ``range(n)`` in order, :data:`CHUNK_ROWS` (or ``rows``) at a time.

    Examples
    --------
    >>> list(row_chunks(5, rows=2))
    [slice(0, 2, None), slice(2, 4, None), slice(4, 6, None)]
    """
    step = int(rows or CHUNK_ROWS)
    return [slice(start, start + step) for start in range(0, n, step)]


def in_row_chunks(func, *arrays):
    """``func(*arrays)`` computed a chunk of rows at a time into one output array, so that
    a row-wise computation on a long record holds its temporaries for one chunk only.

    ``func`` must work row by row (row k of its result depends on row k of each input
    only); the arrays share their first axis. Arrays of fewer than two dimensions, and
    records of one chunk or less, are passed to ``func`` whole.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.arange(6.0).reshape(3, 2)
    >>> in_row_chunks(lambda a: a * 2, x).tolist()
    [[0.0, 2.0], [4.0, 6.0], [8.0, 10.0]]
    """
    first = arrays[0]
    if first.ndim < 2 or len(first) <= CHUNK_ROWS:
        return func(*arrays)
    out = None
    for rows in row_chunks(len(first)):
        part = func(*(a[rows] for a in arrays))
        if out is None:
            out = np.empty((len(first), *part.shape[1:]), dtype=part.dtype)
        out[rows] = part
    return out
