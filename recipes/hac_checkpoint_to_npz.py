"""Convert one of LEVY's HAC TF checkpoints to the ``.npz`` that recipes/hac_reference_policy.py reads, without tensorflow.

A TF V2 checkpoint is a tensor bundle: ``<prefix>.index`` is a LevelDB table mapping each
variable name to a ``BundleEntryProto`` (dtype, shape, offset and size in the data file)
and ``<prefix>.data-00000-of-00001`` holds the raw little-endian tensors. This reads the
float32 tensors of a one-shard, uncompressed bundle (what LEVY's checkpoints are) and keeps
the non-target networks, named as the tensorflow one-liner in hac_reference_policy.py names
them (``/`` -> ``.``). Checked on LEVY's 3-level ant reacher: the converted policy's greedy
success in our env is HAC's (86 %, docs/results.md).

Example:
    git -C HAC show HEAD:ant_environments/ant_reacher_3_levels/models/HAC.ckpt-99.index > r3.index
    git -C HAC show HEAD:ant_environments/ant_reacher_3_levels/models/HAC.ckpt-99.data-00000-of-00001 \\
        > r3.data-00000-of-00001
    python recipes/hac_checkpoint_to_npz.py r3 hac_reacher_3.npz
"""

import argparse
import struct

import numpy as np

_MAGIC = bytes.fromhex("57fb808b247547db")  # LevelDB table footer
_DT_FLOAT = 1


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = buf[i]
        i += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return value, i


def _block(buf: bytes, offset: int, size: int):
    """(key, value) pairs of one table block (keys share prefixes with the previous key)."""
    if buf[offset + size] != 0:
        raise ValueError("compressed table block: not supported")
    block = buf[offset : offset + size]
    n_restarts = struct.unpack("<I", block[-4:])[0]
    end, i, key = len(block) - 4 - 4 * n_restarts, 0, b""
    while i < end:
        shared, i = _varint(block, i)
        own, i = _varint(block, i)
        n, i = _varint(block, i)
        key = key[:shared] + block[i : i + own]
        i += own
        yield key, block[i : i + n]
        i += n


def _fields(buf: bytes) -> list[tuple[int, object]]:
    """(field number, value) of a protobuf message: ints for varints, bytes otherwise."""
    i, out = 0, []
    while i < len(buf):
        tag, i = _varint(buf, i)
        kind = tag & 7
        if kind == 0:
            value, i = _varint(buf, i)
        elif kind == 2:
            n, i = _varint(buf, i)
            value, i = buf[i : i + n], i + n
        elif kind in (1, 5):
            n = 8 if kind == 1 else 4
            value, i = buf[i : i + n], i + n
        else:
            raise ValueError(f"protobuf wire type {kind}: not supported")
        out.append((tag >> 3, value))
    return out


def read_checkpoint(prefix: str) -> dict[str, np.ndarray]:
    """Every float32 tensor of the bundle ``prefix`` by its TF name."""
    with open(prefix + ".index", "rb") as f:
        index = f.read()
    with open(prefix + ".data-00000-of-00001", "rb") as f:
        data = f.read()
    footer = index[-48:]
    if footer[-8:] != _MAGIC:
        raise ValueError(f"{prefix}.index is not a LevelDB table")
    _, i = _varint(footer, 0)  # metaindex block handle: unused
    _, i = _varint(footer, i)
    offset, i = _varint(footer, i)
    size, _ = _varint(footer, i)
    tensors = {}
    for _, handle in _block(index, offset, size):
        block_offset, j = _varint(handle, 0)
        block_size, _ = _varint(handle, j)
        for key, value in _block(index, block_offset, block_size):
            if not key:
                continue  # the bundle header
            entry = dict(_fields(value))
            if entry.get(1, 0) != _DT_FLOAT:
                continue  # e.g. the int64 global step
            shape = [dict(_fields(dim)).get(1, 0) for n, dim in _fields(entry.get(2, b"")) if n == 2]
            start, nbytes = entry.get(4, 0), entry.get(5, 0)
            tensors[key.decode()] = np.frombuffer(data[start : start + nbytes], "<f4").reshape(shape)
    return tensors


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("prefix", help="checkpoint prefix: <prefix>.index and <prefix>.data-00000-of-00001")
    p.add_argument("out", help="the .npz to write")
    args = p.parse_args()
    try:
        tensors = read_checkpoint(args.prefix)
    except (OSError, ValueError) as e:
        p.error(f"prefix: {e}")
    np.savez(args.out, **{k.replace("/", "."): v for k, v in tensors.items() if "target" not in k})
    print(f"{args.out}: {sum('target' not in k for k in tensors)} tensors")
