"""Find tensors an ONNX model keeps *outside* its file, reading the protobuf wire format directly.

The runtime loads a model from the bytes it hashed (pdckd.runtime.manifest), so what onnxruntime
runs is what was verified. A model whose weights live in an external ``.data`` file would defeat
that: onnxruntime would open the other file by path, unhashed. Such models are refused before a
session is built. ``pdckd.runtime`` may not import the ``onnx`` package, so this module walks just
the messages that can hold a tensor (field numbers from onnx.proto3, IR version 10):

    ModelProto         graph=7, training_info=20, functions=25
    TrainingInfoProto  initialization=1, algorithm=2          (GraphProto)
    FunctionProto      node=7
    GraphProto         node=1, initializer=5, sparse_initializer=15
    NodeProto          attribute=5
    AttributeProto     t=5, g=6, tensors=10, graphs=11, sparse_tensor=22, sparse_tensors=23
    SparseTensorProto  values=1, indices=2                    (TensorProto)
    TensorProto        name=8, external_data=13, data_location=14 (EXTERNAL = 1)

Everything else (raw weight bytes included) is skipped by its length prefix, so a 1 MB model is
walked in well under a millisecond of Python per message actually visited.
"""

from __future__ import annotations

from .errors import PdckdRuntimeError

_VARINT, _I64, _LEN, _I32 = 0, 1, 2, 5
_EXTERNAL = 1  # TensorProto.DataLocation.EXTERNAL


class WireError(PdckdRuntimeError, ValueError):
    """The bytes are not a well-formed protobuf message (truncated or not ONNX)."""


def _varint(buf: memoryview, i: int) -> tuple[int, int]:
    shift = result = 0
    while True:
        if i >= len(buf):
            raise WireError("truncated varint")
        b = buf[i]
        i += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, i
        shift += 7
        if shift > 63:
            raise WireError("varint longer than 10 bytes")


def _fields(buf: memoryview):
    """Yield (field number, wire type, value): an int for varints, a memoryview for LEN fields."""
    i, n = 0, len(buf)
    while i < n:
        key, i = _varint(buf, i)
        field, wt = key >> 3, key & 7
        if wt == _VARINT:
            v, i = _varint(buf, i)
        elif wt == _LEN:
            size, i = _varint(buf, i)
            if i + size > n:
                raise WireError(f"field {field}: length {size} runs past the end of the message")
            v, i = buf[i: i + size], i + size
        elif wt == _I64:
            v, i = None, i + 8
        elif wt == _I32:
            v, i = None, i + 4
        else:
            raise WireError(f"field {field}: unsupported wire type {wt}")
        if i > n:
            raise WireError(f"field {field}: truncated")
        yield field, wt, v


def _tensor(buf: memoryview, where: str, out: list[str]) -> None:
    name, external = "", False
    for f, wt, v in _fields(buf):
        if f == 8 and wt == _LEN:
            name = bytes(v).decode("utf-8", "replace")
        elif (f == 13 and wt == _LEN) or (f == 14 and wt == _VARINT and v == _EXTERNAL):
            external = True
    if external:
        out.append(f"{where}{name or '<unnamed tensor>'}")


def _sparse(buf: memoryview, where: str, out: list[str]) -> None:
    for f, wt, v in _fields(buf):
        if f in (1, 2) and wt == _LEN:
            _tensor(v, where, out)


def _attribute(buf: memoryview, where: str, out: list[str]) -> None:
    for f, wt, v in _fields(buf):
        if wt != _LEN:
            continue
        if f in (5, 10):
            _tensor(v, where, out)
        elif f in (6, 11):
            _graph(v, where + "subgraph/", out)
        elif f in (22, 23):
            _sparse(v, where, out)


def _node(buf: memoryview, where: str, out: list[str]) -> None:
    for f, wt, v in _fields(buf):
        if f == 5 and wt == _LEN:
            _attribute(v, where, out)


def _graph(buf: memoryview, where: str, out: list[str]) -> None:
    for f, wt, v in _fields(buf):
        if wt != _LEN:
            continue
        if f == 1:
            _node(v, where, out)
        elif f == 5:
            _tensor(v, where, out)
        elif f == 15:
            _sparse(v, where, out)


def external_tensors(model: bytes) -> list[str]:
    """Names of every tensor of a serialised ONNX ModelProto stored outside the file (empty list:
    self-contained). Raises WireError when the bytes are not a well-formed protobuf message."""
    out: list[str] = []
    for f, wt, v in _fields(memoryview(model)):
        if wt != _LEN:
            continue
        if f == 7:
            _graph(v, "", out)
        elif f == 20:
            for g, gwt, gv in _fields(v):
                if g in (1, 2) and gwt == _LEN:
                    _graph(gv, "training_info/", out)
        elif f == 25:
            for g, gwt, gv in _fields(v):
                if g == 7 and gwt == _LEN:
                    _node(gv, "function/", out)
    return out
