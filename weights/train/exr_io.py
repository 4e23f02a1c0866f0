"""Minimal OpenEXR reader and writer in numpy, for the training recipe.

The opencv-python-headless wheels are built without OpenEXR (``cv2.getBuildInformation()``
says ``OpenEXR: NO``), so ``cv2.imread`` cannot read the depth maps ``pano-gpu`` writes.
This module reads what the ``exr`` crate writes and what datasets ship:

- single-part files (and part 0 of multi-part ones), scan lines or tiles (one level);
- compression NONE, RLE, ZIPS and ZIP (PIZ, PXR24, B44 and DWA are refused by name);
- HALF, FLOAT and UINT channels, returned as float32.

``pano-gpu`` writes one FLOAT channel named ``Y`` with ``Encoding::FAST_LOSSLESS`` (RLE,
64x64 tiles), so that is what ``write_exr`` writes by default, for tests and fake data.
"""

import struct
import zlib

import numpy as np

MAGIC = 20000630
PIXEL_TYPES = {0: np.dtype("<u4"), 1: np.dtype("<f2"), 2: np.dtype("<f4")}
COMPRESSIONS = {0: "none", 1: "rle", 2: "zips", 3: "zip", 4: "piz", 5: "pxr24", 6: "b44", 7: "b44a",
                8: "dwaa", 9: "dwab", 10: "htj2k256", 11: "htj2k32"}
LINES_PER_BLOCK = {0: 1, 1: 1, 2: 1, 3: 16, 4: 32, 5: 16, 6: 32, 7: 32, 8: 32, 9: 256}


class ExrError(ValueError):
    pass


def _cstring(data, pos):
    end = data.index(b"\0", pos)
    return data[pos:end].decode("latin-1"), end + 1


def _parse_header(data, pos):
    header = {}
    while True:
        if data[pos] == 0:
            return header, pos + 1
        name, pos = _cstring(data, pos)
        kind, pos = _cstring(data, pos)
        (size,) = struct.unpack_from("<i", data, pos)
        pos += 4
        value = data[pos:pos + size]
        pos += size
        if kind == "chlist":
            channels, p = [], 0
            while value[p] != 0:
                cname, p = _cstring(value, p)
                ptype, _linear, xs, ys = struct.unpack_from("<iB3xii", value, p)
                p += 16
                channels.append((cname, ptype, xs, ys))
            header[name] = channels
        elif kind == "compression" or kind == "lineOrder":
            header[name] = value[0]
        elif kind == "box2i":
            header[name] = struct.unpack("<4i", value)
        elif kind == "tiledesc":
            header[name] = struct.unpack("<IIB", value)
        elif kind == "int":
            header[name] = struct.unpack("<i", value)[0]
        elif kind == "string":
            header[name] = value.decode("latin-1")
        else:
            header[name] = value


def _reconstruct(buf):
    """Undo OpenEXR's byte predictor and the split into two byte halves (RLE and ZIP)."""
    t = np.frombuffer(buf, dtype=np.uint8).astype(np.int64)
    if t.size > 1:
        t[1:] -= 128
        t = np.cumsum(t) & 0xFF
    t = t.astype(np.uint8)
    out = np.empty_like(t)
    half = (t.size + 1) // 2
    out[0::2] = t[:half]
    out[1::2] = t[half:]
    return out.tobytes()


def _rle_unpack(buf, expected):
    out = bytearray()
    pos, n = 0, len(buf)
    while pos < n and len(out) < expected:
        count = buf[pos] - 256 if buf[pos] > 127 else buf[pos]
        pos += 1
        if count < 0:
            out += buf[pos:pos - count]
            pos -= count
        else:
            out += bytes((buf[pos],)) * (count + 1)
            pos += 1
    return bytes(out)


def _decompress(compression, buf, expected, path):
    if len(buf) == expected:  # stored uncompressed (any method, when it did not shrink)
        return buf
    if compression == 1:
        raw = _reconstruct(_rle_unpack(buf, expected))
    elif compression in (2, 3):
        raw = _reconstruct(zlib.decompress(buf))
    else:
        raise ExrError(f"{path}: {COMPRESSIONS.get(compression, compression)} compression is not supported "
                       "(NONE, RLE, ZIPS and ZIP are)")
    if len(raw) != expected:
        raise ExrError(f"{path}: a block decompressed to {len(raw)} bytes, expected {expected}")
    return raw


def read_exr(path):
    """All channels of part 0 as float32 arrays (H, W), keyed by channel name."""
    with open(path, "rb") as f:
        data = f.read()
    if len(data) < 8 or struct.unpack_from("<i", data, 0)[0] != MAGIC:
        raise ExrError(f"{path}: not an OpenEXR file")
    (version,) = struct.unpack_from("<I", data, 4)
    tiled_flag, deep, multipart = bool(version & 0x200), bool(version & 0x800), bool(version & 0x1000)
    if deep:
        raise ExrError(f"{path}: deep images are not supported")
    pos, headers = 8, []
    while True:
        header, pos = _parse_header(data, pos)
        headers.append(header)
        if not multipart:
            break
        if data[pos] == 0:
            pos += 1
            break
    chunk_counts = []
    for header in headers:
        x0, y0, x1, y1 = header["dataWindow"]
        w, h = x1 - x0 + 1, y1 - y0 + 1
        tiled = tiled_flag if not multipart else "tiled" in header.get("type", "")
        header["_size"], header["_tiled"] = (w, h), tiled
        if "chunkCount" in header:
            chunk_counts.append(header["chunkCount"])
        elif tiled:
            tw, th, mode = header["tiles"]
            if mode & 0xF != 0:
                raise ExrError(f"{path}: mip-mapped tiles are not supported")
            chunk_counts.append(-(-w // tw) * -(-h // th))
        else:
            lines = LINES_PER_BLOCK.get(header["compression"], 1)
            chunk_counts.append(-(-h // lines))
    offsets = []
    for count in chunk_counts:
        offsets.append(struct.unpack_from(f"<{count}Q", data, pos))
        pos += 8 * count
    header = headers[0]
    w, h = header["_size"]
    x_min, y_min = header["dataWindow"][:2]
    channels = sorted(header["channels"], key=lambda c: c[0])
    for name, _t, xs, ys in channels:
        if xs != 1 or ys != 1:
            raise ExrError(f"{path}: subsampled channel {name} is not supported")
    dtypes = [PIXEL_TYPES[c[1]] for c in channels]
    planes = [np.zeros((h, w), dtype=dt) for dt in dtypes]
    compression = header["compression"]
    for offset in offsets[0]:
        p = offset + (4 if multipart else 0)
        if header["_tiled"]:
            tx, ty, lx, ly, size = struct.unpack_from("<5i", data, p)
            p += 20
            if lx or ly:
                continue
            tw, th, _ = header["tiles"]
            bx, by = tx * tw, ty * th
            bw, bh = min(tw, w - bx), min(th, h - by)
        else:
            y, size = struct.unpack_from("<2i", data, p)
            p += 8
            lines = LINES_PER_BLOCK.get(compression, 1)
            bx, by = 0, y - y_min
            bw, bh = w, min(lines, h - by)
        row_bytes = [bw * dt.itemsize for dt in dtypes]
        expected = bh * sum(row_bytes)
        raw = _decompress(compression, data[p:p + size], expected, path)
        block = np.frombuffer(raw, dtype=np.uint8).reshape(bh, sum(row_bytes))
        start = 0
        for plane, dt, nb in zip(planes, dtypes, row_bytes):
            plane[by:by + bh, bx:bx + bw] = block[:, start:start + nb].copy().view(dt).reshape(bh, bw)
            start += nb
    return {name: plane.astype(np.float32) for (name, *_), plane in zip(channels, planes)}


def read_depth(path):
    """The depth channel of an EXR (Y, Z, depth or R, else the first), float32 (H, W)."""
    channels = read_exr(path)
    for name in ("Y", "Z", "depth", "R"):
        if name in channels:
            return channels[name]
    return next(iter(channels.values()))


# --- writing ---------------------------------------------------------------------


def _attr(name, kind, value):
    return name.encode() + b"\0" + kind.encode() + b"\0" + struct.pack("<i", len(value)) + value


def _predict(raw):
    """OpenEXR's split into two byte halves and byte predictor (before RLE or ZIP)."""
    t = np.frombuffer(raw, dtype=np.uint8)
    half = (t.size + 1) // 2
    s = np.empty_like(t)
    s[:half] = t[0::2]
    s[half:] = t[1::2]
    d = s.astype(np.int64)
    d[1:] = (s[1:].astype(np.int64) - s[:-1].astype(np.int64) + 128) & 0xFF
    return d.astype(np.uint8).tobytes()


def _rle_pack(buf):
    out = bytearray()
    n, start = len(buf), 0
    while start < n:
        end = start + 1
        while end < n and buf[end] == buf[start] and end - start < 128:
            end += 1
        if end - start >= 3:
            out.append(end - start - 1)
            out.append(buf[start])
            start = end
        else:
            end = start
            while end < n and end - start < 127 and not (
                    end + 2 < n and buf[end] == buf[end + 1] == buf[end + 2]):
                end += 1
            end = max(end, start + 1)
            out.append((start - end) & 0xFF)
            out += buf[start:end]
            start = end
    return bytes(out)


def write_exr(path, channels, compression="rle", tile=(64, 64), name=None):
    """Writes float32 channels {name: (H, W)} as a single-part FLOAT EXR.

    Defaults mirror what pano-gpu's `exr` crate writes (RLE in 64x64 tiles); `tile=None`
    writes scan lines. compression: none, rle, zips or zip.
    """
    if isinstance(channels, np.ndarray):
        channels = {"Y": channels}
    names = sorted(channels)
    arrays = [np.ascontiguousarray(channels[n], dtype="<f4") for n in names]
    h, w = arrays[0].shape
    code = {"none": 0, "rle": 1, "zips": 2, "zip": 3}[compression]
    chlist = b"".join(n.encode() + b"\0" + struct.pack("<iB3xii", 2, 0, 1, 1) for n in names) + b"\0"
    header = [
        _attr("channels", "chlist", chlist),
        _attr("compression", "compression", bytes((code,))),
        _attr("dataWindow", "box2i", struct.pack("<4i", 0, 0, w - 1, h - 1)),
        _attr("displayWindow", "box2i", struct.pack("<4i", 0, 0, w - 1, h - 1)),
        _attr("lineOrder", "lineOrder", bytes((0,))),
        _attr("pixelAspectRatio", "float", struct.pack("<f", 1.0)),
        _attr("screenWindowCenter", "v2f", struct.pack("<2f", 0.0, 0.0)),
        _attr("screenWindowWidth", "float", struct.pack("<f", 1.0)),
    ]
    if tile is not None:
        header.append(_attr("tiles", "tiledesc", struct.pack("<IIB", tile[0], tile[1], 0)))
    if name is not None:
        header.append(_attr("name", "string", name.encode()))
    head = struct.pack("<iI", MAGIC, 2 | (0x200 if tile is not None else 0)) + b"".join(header) + b"\0"
    blocks = []  # (coordinates prefix, raw bytes)
    if tile is not None:
        tw, th = tile
        for ty in range(-(-h // th)):
            for tx in range(-(-w // tw)):
                ys, xs = slice(ty * th, (ty + 1) * th), slice(tx * tw, (tx + 1) * tw)
                raw = np.concatenate([a[ys, xs] for a in arrays], axis=1).tobytes()
                blocks.append((struct.pack("<4i", tx, ty, 0, 0), raw))
    else:
        lines = LINES_PER_BLOCK[code]
        for y in range(0, h, lines):
            raw = np.concatenate([a[y:y + lines] for a in arrays], axis=1).tobytes()
            blocks.append((struct.pack("<i", y), raw))
    chunks = []
    for prefix, raw in blocks:
        if code == 1:
            packed = _rle_pack(_predict(raw))
        elif code in (2, 3):
            packed = zlib.compress(_predict(raw))
        else:
            packed = raw
        if len(packed) >= len(raw):
            packed = raw
        chunks.append(prefix + struct.pack("<i", len(packed)) + packed)
    offset = len(head) + 8 * len(chunks)
    table = []
    for c in chunks:
        table.append(offset)
        offset += len(c)
    with open(path, "wb") as f:
        f.write(head + struct.pack(f"<{len(table)}Q", *table) + b"".join(chunks))
