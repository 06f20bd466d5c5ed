#!/usr/bin/env python3
"""Writes the .npz fixtures for src/model/npz.rs into tests/data/npz/.

Run from anywhere: `python3 tests/data/gen_npz.py`. Needs numpy. The zip timestamps are
pinned so that rerunning gives byte-identical files (the Rust tests only depend on content,
but stable bytes keep diffs quiet).

Fixtures:
  model_savez.npz        np.savez of a 3-state continuous model with names (stored entries)
  model_compressed.npz   the same with np.savez_compressed (deflate entries)
  model_discrete.npz     discrete model: scalar dt, Fortran-order A, float32 C, no names, no D
  object_array.npz       one object array (pickled) -> must be rejected
  truncated.npz          first 60% of model_savez.npz
  dtypes.npz             assorted dtypes / layouts for parse_npy (not a model)
  streamed.npz           model_savez written to a non-seekable stream: entries use data
                         descriptors (flag bit 3, zero sizes in the local headers)
  zip64_full.npz         hand-built stored zip with ZIP64 extras in the central directory too
                         and a ZIP64 end-of-central-directory record + locator
  expected.json          exact contents: floats as repr() strings, flattened C order + shape
"""

import io
import json
import os
import struct
import types
import zipfile
import zlib

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "npz")

# Pin zip timestamps (zipfile stamps entries with time.localtime(time.time())).
_FIXED_TIME = (2020, 1, 1, 0, 0, 0, 2, 1, 0)
zipfile.time = types.SimpleNamespace(
    time=lambda: 0.0, localtime=lambda *_a: _FIXED_TIME
)


def path(name):
    return os.path.join(OUT, name)


# --- model (1)/(2): continuous, named ---------------------------------------------------
A1 = np.array(
    [
        [0.123456789, 1.0, 0.0],
        [-2.5, -0.3125, 1.0 / 3.0],
        [0.0, 4.0e-7, -1.25e3],
    ]
)
# columns: de (control), wg (disturbance)
B1 = np.array([[0.0, 0.7], [1.5, -0.01], [2.0 / 7.0, 0.0]])
C1 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 57.29577951308232]])
D1 = np.array([[0.0, 0.0], [0.25, -1.0e-3]])
MODEL1 = dict(
    A=A1,
    B=B1,
    C=C1,
    D=D1,
    states=np.array(["u", "w", "θ"]),
    inputs=np.array(["de", "wg"]),
    outputs=np.array(["u", "theta_deg"]),
    disturbance_inputs=np.array(["wg"]),
)

# --- model (3): discrete, Fortran A, float32 C, no names --------------------------------
A3 = np.asfortranarray(
    np.array([[0.9, 0.1, 0.0], [-0.05, 0.95, 0.02], [0.0, 0.3, 0.7]])
)
B3 = np.array([[0.0], [0.01], [0.1]])
C3 = np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 1.0 / 3.0]], dtype=np.float32)
DT3 = np.float64(0.02)
MODEL3 = dict(A=A3, B=B3, C=C3, dt=DT3)

# --- dtypes: assorted layouts for the .npy parser ---------------------------------------
DTYPES = dict(
    f8_be=np.array([1.5, -2.0, 1e300], dtype=">f8"),
    f4_le=np.array([[0.1, -3.5]], dtype="<f4"),
    f2=np.array([1.0, -0.5, 65504.0, 6.0e-8], dtype="<f2"),
    i8=np.array([-(2**40), 7, 0], dtype="<i8"),
    i4_be=np.array([-1, 2], dtype=">i4"),
    i2=np.array([-300, 300], dtype="<i2"),
    i1=np.array([-128, 127], dtype="i1"),
    u8=np.array([2**53, 1], dtype="<u8"),
    u2_be=np.array([65535], dtype=">u2"),
    u1=np.array([0, 255], dtype="u1"),
    b1=np.array([True, False, True]),
    scalar=np.array(3.25),
    empty=np.zeros((0, 3)),
    f3d_fortran=np.asfortranarray(np.arange(24, dtype="<f8").reshape(2, 3, 4) * 0.5),
    u_be=np.array(["ab", "", "ŝx"], dtype=">U3"),
    strings2d=np.array([["a", "bb"], ["ccc", "d"]]),
    strings_fortran=np.asfortranarray(np.array([["a", "bb"], ["ccc", "d"]])),
    bytes_s=np.array([b"de", b"w"]),
)


def expected_of(arr):
    arr = np.asarray(arr)
    shape = list(arr.shape)
    flat = np.ascontiguousarray(arr).reshape(-1)
    if arr.dtype.kind in "US":
        vals = [v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in flat]
        return {"shape": shape, "strings": vals}
    return {"shape": shape, "data": [repr(float(v)) for v in flat]}


def write_streamed(fname, arrays):
    """np.savez into a write-only, non-seekable stream: zipfile then sets flag bit 3 and
    writes data descriptors after each entry (local header sizes are 0)."""

    class Sink(io.RawIOBase):
        def __init__(self):
            self.buf = bytearray()

        def writable(self):
            return True

        def seekable(self):
            return False

        def write(self, b):
            self.buf += b
            return len(b)

    sink = Sink()
    np.savez(sink, **arrays)
    with open(fname, "wb") as f:
        f.write(bytes(sink.buf))


def npy_bytes(arr):
    b = io.BytesIO()
    np.lib.format.write_array(b, np.asanyarray(arr))
    return b.getvalue()


def write_zip64_full(fname, arrays):
    """Stored zip where *every* size/offset goes through ZIP64: 0xFFFFFFFF in the fixed
    fields of local and central headers, ZIP64 extra fields in both, and a ZIP64 EOCD
    record + locator with 0xFFFF/0xFFFFFFFF in the classic EOCD. numpy itself only does
    this for >4 GiB archives, so it is hand-built here."""
    out = bytearray()
    central = bytearray()
    for key, arr in arrays.items():
        name = (key + ".npy").encode()
        data = npy_bytes(arr)
        crc = zlib.crc32(data) & 0xFFFFFFFF
        offset = len(out)
        extra = struct.pack("<HHQQ", 1, 16, len(data), len(data))
        out += struct.pack(
            "<IHHHHHIIIHH", 0x04034B50, 45, 0, 0, 0, 0x21, crc,
            0xFFFFFFFF, 0xFFFFFFFF, len(name), len(extra),
        )
        out += name + extra + data
        cextra = struct.pack("<HHQQQ", 1, 24, len(data), len(data), offset)
        central += struct.pack(
            "<IHHHHHHIIIHHHHHII", 0x02014B50, 45, 45, 0, 0, 0, 0x21, crc,
            0xFFFFFFFF, 0xFFFFFFFF, len(name), len(cextra), 0, 0, 0, 0, 0xFFFFFFFF,
        )
        central += name + cextra
    cd_offset = len(out)
    out += central
    z64_offset = len(out)
    n = len(arrays)
    out += struct.pack(
        "<IQHHIIQQQQ", 0x06064B50, 44, 45, 45, 0, 0, n, n, len(central), cd_offset
    )
    out += struct.pack("<IIQI", 0x07064B50, 0, z64_offset, 1)
    out += struct.pack(
        "<IHHHHIIH", 0x06054B50, 0xFFFF, 0xFFFF, 0xFFFF, 0xFFFF,
        0xFFFFFFFF, 0xFFFFFFFF, 0,
    )
    with open(fname, "wb") as f:
        f.write(out)


def check_loads(fname, arrays):
    with np.load(fname) as z:
        assert list(z.keys()) == list(arrays.keys()), (fname, list(z.keys()))
        for k, v in arrays.items():
            got = z[k]
            assert got.dtype == np.asarray(v).dtype and np.array_equal(got, v), (fname, k)


def main():
    os.makedirs(OUT, exist_ok=True)
    np.savez(path("model_savez.npz"), **MODEL1)
    np.savez_compressed(path("model_compressed.npz"), **MODEL1)
    np.savez(path("model_discrete.npz"), **MODEL3)
    np.savez(path("object_array.npz"), names=np.array([1, "a"], dtype=object))
    with open(path("model_savez.npz"), "rb") as f:
        full = f.read()
    with open(path("truncated.npz"), "wb") as f:
        f.write(full[: int(len(full) * 0.6)])
    np.savez(path("dtypes.npz"), **DTYPES)
    write_streamed(path("streamed.npz"), MODEL1)
    write_zip64_full(path("zip64_full.npz"), MODEL1)

    for f, arrays in [
        ("model_savez.npz", MODEL1),
        ("model_compressed.npz", MODEL1),
        ("model_discrete.npz", MODEL3),
        ("dtypes.npz", DTYPES),
        ("streamed.npz", MODEL1),
        ("zip64_full.npz", MODEL1),
    ]:
        check_loads(path(f), arrays)
    with zipfile.ZipFile(path("streamed.npz")) as z:
        assert all(i.flag_bits & 0x08 for i in z.infolist())
    with zipfile.ZipFile(path("model_compressed.npz")) as z:
        assert all(i.compress_type == zipfile.ZIP_DEFLATED for i in z.infolist())
    assert np.isfortran(np.load(path("model_discrete.npz"))["A"])

    expected = {
        "model": {k: expected_of(v) for k, v in MODEL1.items()},
        "model_discrete": {k: expected_of(v) for k, v in MODEL3.items()},
        "dtypes": {k: expected_of(v) for k, v in DTYPES.items()},
    }
    with open(path("expected.json"), "w", encoding="utf-8") as f:
        json.dump(expected, f, indent=1, ensure_ascii=False)
        f.write("\n")
    print("wrote", sorted(os.listdir(OUT)))


if __name__ == "__main__":
    main()
