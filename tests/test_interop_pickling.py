"""The streaming pickle writer: what it writes loads as the value it was given."""

import io
import pickle
import pickletools

import numpy as np
import pytest

from vinebench.interop.pickling import AsList, Foreign, PickleStream


class Tuple:
    """Stands for a reader's class: made by pickle without __init__, given its attributes."""

    def __init__(self):
        raise AssertionError("pickle must not call __init__")


def test_streamed_containers_load_as_the_values_written_across_batches():
    rng = np.random.default_rng(0)
    expected = {}
    buf = io.BytesIO()
    stream = PickleStream(buf)
    with stream.dict() as put:
        for i in range(2500):  # more items than one SETITEMS batch
            ints = rng.integers(-(2**40), 2**40, size=i % 5)
            wide = np.arange(70_000, 71_200)[: 1200 * (i % 500 == 0)]  # > one APPENDS batch
            value = {"name": f"scan {i} é", "small": AsList(np.arange(i % 3)), "wide": AsList(wide),
                     "big": AsList(ints), "x": i * 0.5 - 1e300 * (i == 7), "none": None,
                     "flag": i % 2 == 0, "pair": (i, -i), "ints": [1, -5, 2**62]}
            put(i, value)
            expected[i] = {**value, "small": list(range(i % 3)),
                           "wide": wide.tolist(),
                           "big": ints.tolist()}
        put("empty", [])
    stream.close()
    expected["empty"] = []
    data = buf.getvalue()
    pickletools.dis(data, out=io.StringIO())
    assert pickle.loads(data) == expected


def test_arrays_and_foreign_objects_load_with_their_types():
    buf = io.BytesIO()
    stream = PickleStream(buf)
    stream.write([Foreign(__name__, "Tuple", {"id": k, "positives": np.array([k, k + 1]),
                                              "position": np.array([5e6 + k, 4e5])})
                  for k in range(3)])
    stream.close()
    loaded = pickle.loads(buf.getvalue())
    assert [type(t) for t in loaded] == [Tuple] * 3
    assert loaded[2].positives.dtype == np.int64 and loaded[2].positives.tolist() == [2, 3]
    assert loaded[1].position.dtype == np.float64 and loaded[1].position.tolist() == [5e6 + 1, 4e5]
    globals_ = [arg for op, arg, _ in pickletools.genops(buf.getvalue()) if op.name == "GLOBAL"]
    assert globals_ == [f"{__name__} Tuple", "numpy array"]  # each looked up once, then memoised
    with pytest.raises(TypeError, match="cannot write a set"):
        PickleStream(io.BytesIO()).write({1})
