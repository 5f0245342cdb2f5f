"""Numpy arrays as message fields: on the wire a map of dtype, shape and raw little-endian bytes.

A field declared with :func:`array_field` holds a ``numpy.ndarray`` in Python, validates dtype, rank,
shape and finiteness when a message is built or decoded, and serialises to ``{"dtype", "shape", "data"}``
(``data`` as bytes for msgpack, base64 in JSON).
"""

from __future__ import annotations

import base64
import math
import warnings
from typing import Annotated, Any

import numpy as np
from pydantic import GetCoreSchemaHandler, GetJsonSchemaHandler
from pydantic_core import PydanticCustomError, core_schema

# dtype name on the wire -> numpy dtype. Explicit little-endian so bytes mean the same on every host.
WIRE_DTYPES: dict[str, np.dtype] = {
    "bool": np.dtype("?"),
    "uint8": np.dtype("u1"),
    "uint16": np.dtype("<u2"),
    "int32": np.dtype("<i4"),
    "int64": np.dtype("<i8"),
    "float32": np.dtype("<f4"),
    "float64": np.dtype("<f8"),
}
_NAME_OF = {dtype: name for name, dtype in WIRE_DTYPES.items()}
# The finiteness test squares values; large finite ones overflow there and are then checked one by one.
warnings.filterwarnings("ignore", "overflow encountered in dot", RuntimeWarning, __name__)
MAX_ARRAY_BYTES = 64 * 1024 * 1024
LENT_ARRAY_BYTES = 16 * 1024


def _wire_name(dtype: np.dtype) -> str | None:
    return _NAME_OF.get(dtype.newbyteorder("<") if dtype.byteorder == ">" else dtype)


class ArraySpec:
    """Constraints of one array field; ``None`` in ``shape`` means any length on that axis."""

    def __init__(
        self,
        dtypes: tuple[str, ...],
        shape: tuple[int | None, ...] | None = None,
        ndim: int | None = None,
        finite: bool = True,
    ) -> None:
        unknown = [d for d in dtypes if d not in WIRE_DTYPES]
        if unknown:
            raise ValueError(f"unknown wire dtypes {unknown}; allowed: {sorted(WIRE_DTYPES)}")
        self.dtypes = dtypes
        self.shape = shape
        self.ndim = len(shape) if shape is not None else ndim
        self.finite = finite
        self._allowed = {name: WIRE_DTYPES[name] for name in dtypes}
        # A shape with no free axis, as it arrives on the wire (a list).
        self._fixed_shape = list(shape) if shape is not None and None not in shape else None

    # Validation runs for every array of every message sent or received, so the common path is kept
    # short: one dict lookup for the dtype, one loop over the shape, one BLAS call for finiteness.

    def _check_shape(self, shape: tuple[int, ...]) -> None:
        if self.ndim is not None and len(shape) != self.ndim:
            raise PydanticCustomError(
                "array_ndim", "expected a {ndim}-d array, got shape {shape}", {"ndim": self.ndim, "shape": list(shape)}
            )
        if self.shape is not None:
            for axis, (want, got) in enumerate(zip(self.shape, shape)):
                if want is not None and want != got:
                    raise PydanticCustomError(
                        "array_shape", "expected shape {want}, got {got} (axis {axis})",
                        {"want": [w if w is not None else "*" for w in self.shape], "got": list(shape), "axis": axis},
                    )

    def _check_finite(self, array: np.ndarray) -> None:
        # A finite sum of squares proves every element finite; only a non-finite one (which may also be
        # overflow of large finite values) needs the element-wise test.
        flat = array if array.ndim == 1 else array.reshape(-1)
        if flat.size and not math.isfinite(flat.dot(flat)) and not np.isfinite(flat).all():
            raise PydanticCustomError("array_not_finite", "array holds NaN or infinite values", {})

    def check(self, array: np.ndarray) -> np.ndarray:
        """Validate an array built in Python (the sending side)."""
        name = _NAME_OF.get(array.dtype) or _wire_name(array.dtype)
        if name not in self._allowed:
            raise PydanticCustomError(
                "array_dtype", "dtype {got} not allowed here; expected one of {allowed}",
                {"got": str(array.dtype), "allowed": list(self.dtypes)},
            )
        if array.dtype.byteorder == ">":
            array = array.astype(self._allowed[name])
        self._check_shape(array.shape)
        if self.finite and array.dtype.kind == "f":
            self._check_finite(array)
        return array

    def from_wire(self, wire: dict[str, Any]) -> np.ndarray:
        """Validate a received array map and view its bytes as an array (no copy)."""
        try:
            if len(wire) != 3:
                raise KeyError
            name, shape, data = wire["dtype"], wire["shape"], wire["data"]
        except KeyError:
            raise PydanticCustomError(
                "array_keys", "array map must have exactly the keys dtype, shape, data; got {keys}",
                {"keys": sorted(map(str, wire))},
            ) from None
        np_dtype = self._allowed.get(name) if type(name) is str else None
        if np_dtype is None:
            raise PydanticCustomError(
                "array_dtype", "dtype {got} not allowed here; expected one of {allowed}",
                {"got": repr(name)[:40], "allowed": list(self.dtypes)},
            )
        if type(shape) is not list or len(shape) > 8:
            raise _bad_shape(shape)
        count = 1
        for n in shape:
            if type(n) is not int or n < 0:
                raise _bad_shape(shape)
            count *= n
        # A fixed shape that matches needs no further check (the common case: vectors of 3 and 4).
        if shape != self._fixed_shape and (self.shape is not None or (self.ndim is not None and len(shape) != self.ndim)):
            self._check_shape(tuple(shape))
        if type(data) is not bytes:
            data = _as_bytes(data)
        expected = count * np_dtype.itemsize
        if len(data) != expected or expected > MAX_ARRAY_BYTES:
            raise PydanticCustomError(
                "array_size", "shape {shape} of {dtype} needs {expected} bytes, got {got}",
                {"shape": list(shape), "dtype": name, "expected": expected, "got": len(data)},
            )
        array = np.frombuffer(data, np_dtype) if len(shape) == 1 else np.ndarray(shape, np_dtype, data)
        if self.finite and np_dtype.kind == "f":
            self._check_finite(array)
        return array

    def from_wire_value(self, value: Any) -> np.ndarray:
        """A value found where a received message has this array: only an array map is one."""
        if type(value) is dict:
            return self.from_wire(value)
        raise _not_an_array_map(value)

    # -- pydantic integration -------------------------------------------------------------------------

    def _validate(self, value: Any) -> np.ndarray:
        if type(value) is dict:
            return self.from_wire(value)
        if isinstance(value, np.ndarray):
            return self.check(value)
        if isinstance(value, (list, tuple)):
            # Convenience for code and tests; the wire never carries lists.
            return self.check(np.asarray(value, dtype=WIRE_DTYPES[self.dtypes[0]]))
        raise _not_an_array_map(value)

    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler) -> core_schema.CoreSchema:
        return core_schema.no_info_plain_validator_function(
            self._validate,
            serialization=core_schema.plain_serializer_function_ser_schema(
                array_to_wire, info_arg=True, when_used="always"
            ),
        )

    def __get_pydantic_json_schema__(self, schema: core_schema.CoreSchema, handler: GetJsonSchemaHandler) -> dict:
        return self.json_schema()

    def json_schema(self) -> dict[str, Any]:
        """The JSON form of an array of this field: ``data`` is base64 text. The msgpack form differs only
        in ``data`` (see :func:`binary_array_data`); ``ARRAY_MARKER`` lets a schema be turned into it."""
        size = {"type": "integer", "minimum": 0}
        if self.shape is not None:
            shape = {"type": "array", "prefixItems": [size if n is None else {"const": n} for n in self.shape],
                     "minItems": len(self.shape), "maxItems": len(self.shape)}
        else:
            shape = {"type": "array", "items": size, "maxItems": 8}
            if self.ndim is not None:
                shape.update(minItems=self.ndim, maxItems=self.ndim)
        return {
            "type": "object",
            "description": "n-d array: dtype name, shape, raw little-endian bytes in C order (base64 in JSON)",
            "properties": {
                "dtype": {"type": "string", "enum": list(self.dtypes)},
                "shape": shape,
                "data": {"type": "string", "contentEncoding": "base64"},
            },
            "required": ["dtype", "shape", "data"],
            "additionalProperties": False,
            ARRAY_MARKER: {"finite": self.finite},
        }


# Marks an array map in a JSON schema (its value says whether NaN and infinity are refused).
ARRAY_MARKER = "x-chorus-array"


def binary_array_data() -> dict[str, Any]:
    """The ``data`` of an array map in its msgpack form. JSON Schema has no bytes type: the msgpack type
    is named in ``x-msgpack``, and ``type`` is left out so that a validator run over unpacked msgpack
    accepts the bytes."""
    return {"x-msgpack": "bin", "contentMediaType": "application/octet-stream",
            "description": "product(shape) × the dtype's size bytes: the elements, little-endian, in C order"}


def array_field(
    *dtypes: str,
    shape: tuple[int | None, ...] | None = None,
    ndim: int | None = None,
    finite: bool = True,
) -> Any:
    """An annotated ``np.ndarray`` type for a message field, e.g. ``array_field("float64", ndim=1)``."""
    return Annotated[np.ndarray, ArraySpec(dtypes, shape=shape, ndim=ndim, finite=finite)]


def array_to_wire(array: np.ndarray, info: Any = None) -> dict[str, Any]:
    name = _NAME_OF.get(array.dtype) or _wire_name(array.dtype)
    if name is None:
        raise ValueError(f"dtype {array.dtype} cannot travel; allowed: {sorted(WIRE_DTYPES)}")
    # Validated arrays are little-endian already; tobytes() is C order whatever the strides.
    data = array.tobytes() if array.dtype.byteorder != ">" else array.astype(WIRE_DTYPES[name]).tobytes()
    if info is not None and info.mode == "json":
        return {"dtype": name, "shape": list(array.shape), "data": base64.b64encode(data).decode("ascii")}
    return {"dtype": name, "shape": list(array.shape), "data": data}


def array_to_msgpack(array: np.ndarray) -> dict[str, Any]:
    """An array as its msgpack map; a large contiguous one lends its own memory as ``data``, so that
    msgpack copies it once, into the payload (below that size the copy costs less than the lending)."""
    name = _NAME_OF.get(array.dtype)
    if name is None or array.nbytes < LENT_ARRAY_BYTES or not array.flags.c_contiguous:
        return array_to_wire(array)
    return {"dtype": name, "shape": list(array.shape), "data": array.data}


def _not_an_array_map(value: Any) -> PydanticCustomError:
    return PydanticCustomError(
        "array_type", "expected an array map {{dtype, shape, data}}, got {type}", {"type": type(value).__name__}
    )


def _as_bytes(data: Any) -> bytes:
    if type(data) is bytes:
        return data
    if isinstance(data, (bytearray, memoryview)):
        return bytes(data)
    if isinstance(data, str):  # JSON form
        try:
            return base64.b64decode(data, validate=True)
        except ValueError as error:
            raise PydanticCustomError("array_data", "data is not valid base64: {e}", {"e": str(error)}) from None
    raise PydanticCustomError("array_data", "data must be bytes, got {type}", {"type": type(data).__name__})


def _bad_shape(shape: Any) -> PydanticCustomError:
    return PydanticCustomError(
        "array_shape", "shape must be a list of at most 8 non-negative integers, got {got}", {"got": repr(shape)[:80]}
    )
