import base64

import numpy as np
import pytest
from pydantic import BaseModel, ConfigDict, ValidationError

from schemas.arrays import WIRE_DTYPES, array_field, array_to_wire


class Holder(BaseModel):
    model_config = ConfigDict(arbitrary_types_allowed=True)
    any_vector: array_field("float64", "float32", ndim=1)
    image: array_field("uint8", shape=(None, None, 3)) = np.zeros((2, 2, 3), np.uint8)


@pytest.mark.parametrize("dtype", sorted(WIRE_DTYPES))
def test_every_wire_dtype_round_trips_bit_exact(dtype):
    spec = array_field(dtype, ndim=2).__metadata__[0]
    array = (np.arange(12) % 2 == 0) if dtype == "bool" else np.arange(12).astype(WIRE_DTYPES[dtype])
    array = array.reshape(3, 4)
    back = spec.from_wire(array_to_wire(array))
    assert back.dtype == WIRE_DTYPES[dtype] and back.shape == (3, 4)
    assert back.tobytes() == array.tobytes()


def test_wire_form_is_dtype_shape_and_raw_bytes():
    wire = array_to_wire(np.array([1.0, 2.0]))
    assert wire == {"dtype": "float64", "shape": [2], "data": np.array([1.0, 2.0]).tobytes()}


def test_non_contiguous_and_big_endian_arrays_travel_correctly():
    strided = np.arange(10.0)[::2]
    assert Holder(any_vector=strided).model_dump()["any_vector"]["data"] == strided.copy().tobytes()
    big = np.array([1.5, -2.0], dtype=">f8")
    held = Holder(any_vector=big).any_vector
    assert held.dtype == np.dtype("<f8") and held.tolist() == [1.5, -2.0]


def test_json_mode_uses_base64_and_validates_back():
    holder = Holder(any_vector=np.array([1.0, 2.0], np.float32))
    dumped = holder.model_dump(mode="json")
    assert base64.b64decode(dumped["any_vector"]["data"]) == np.array([1.0, 2.0], np.float32).tobytes()
    assert Holder.model_validate(dumped).any_vector.tolist() == [1.0, 2.0]


@pytest.mark.parametrize("bad, error_type, words", [
    ({"dtype": "int64", "shape": [1], "data": b"\0" * 8}, "array_dtype", "not allowed"),
    ({"dtype": "complex128", "shape": [1], "data": b"\0" * 16}, "array_dtype", "not allowed"),
    ({"dtype": "float64", "shape": [2], "data": b"\0" * 8}, "array_size", "needs 16 bytes, got 8"),
    ({"dtype": "float64", "shape": [-1], "data": b""}, "array_shape", "non-negative"),
    ({"dtype": "float64", "shape": [1.5], "data": b""}, "array_shape", "non-negative"),
    ({"dtype": "float64", "shape": [1, 1], "data": b"\0" * 8}, "array_ndim", "1-d"),
    ({"dtype": "float64", "shape": [1], "data": "not base64!"}, "array_data", "base64"),
    ({"dtype": "float64", "shape": [1], "data": 5}, "array_data", "bytes"),
    ({"dtype": "float64", "shape": [1]}, "array_keys", "exactly the keys"),
    ({"dtype": "float64", "shape": [1], "data": b"\0" * 8, "extra": 1}, "array_keys", "exactly the keys"),
    ({"dtype": "float64", "shape": [2], "data": np.array([1.0, np.nan]).tobytes()}, "array_not_finite", "NaN"),
    ({"dtype": "float64", "shape": [1], "data": np.array([np.inf]).tobytes()}, "array_not_finite", "infinite"),
    ("a string", "array_type", "expected an array map"),
])
def test_bad_wire_arrays_are_rejected_with_what_was_wrong(bad, error_type, words):
    with pytest.raises(ValidationError) as caught:
        Holder(any_vector=bad)
    error = caught.value.errors()[0]
    assert error["type"] == error_type and words in error["msg"] and error["loc"] == ("any_vector",)


def test_large_finite_values_are_not_mistaken_for_overflow():
    # Their sum of squares overflows; the element-wise test must still accept them.
    assert Holder(any_vector=np.array([1e200, -1e200])).any_vector[0] == 1e200


def test_fixed_axes_are_checked():
    with pytest.raises(ValidationError, match="expected shape"):
        Holder(any_vector=np.zeros(1), image=np.zeros((2, 2, 4), np.uint8))


def test_received_arrays_are_read_only_views():
    spec = array_field("float64", ndim=1).__metadata__[0]
    array = spec.from_wire(array_to_wire(np.zeros(3)))
    assert not array.flags.writeable
