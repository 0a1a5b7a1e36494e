"""VTK XML UnstructuredGrid (.vtu) files of particles as vertex cells, with point data and field data.

meshio 5.3's writer drops a mesh's field data, where ParaView finds a frame's ``TimeValue``; this
writer keeps it and puts a legend (units, sign convention) in an XML comment. The layout is the one
meshio and ParaView read: binary arrays inline in base64 in the machine's byte order, each behind a
UInt32 header (its byte count, or VTK's block table when compressed with zlib or lzma).
"""

import base64
import lzma
import sys
import zlib

import numpy as np

VTK_TYPES = {
    np.dtype(np.float64): "Float64",
    np.dtype(np.float32): "Float32",
    np.dtype(np.int64): "Int64",
    np.dtype(np.int32): "Int32",
    np.dtype(np.uint8): "UInt8",
}
COMPRESSORS = {"zlib": (zlib, "vtkZLibDataCompressor"), "lzma": (lzma, "vtkLZMADataCompressor")}
BLOCK_BYTES = 32768  # VTK's default compression block
VTK_VERTEX = 1


def _encoded(data, compression):
    raw = np.ascontiguousarray(data).tobytes()
    if compression is None:
        return base64.b64encode(np.uint32(len(raw)).tobytes() + raw)
    module = COMPRESSORS[compression][0]
    blocks = [module.compress(raw[i : i + BLOCK_BYTES]) for i in range(0, len(raw), BLOCK_BYTES)] or [b""]
    last = len(raw) - (len(blocks) - 1) * BLOCK_BYTES
    header = np.array([len(blocks), BLOCK_BYTES, last, *map(len, blocks)], np.uint32)
    return base64.b64encode(header.tobytes()) + base64.b64encode(b"".join(blocks))


def _array(fh, name, data, compression, tuples=False):
    data = np.asarray(data)
    if data.dtype == bool:
        data = data.astype(np.uint8)
    if data.dtype not in VTK_TYPES:
        raise TypeError(f"VTU array {name!r}: dtype {data.dtype} not one of {sorted(map(str, VTK_TYPES))}")
    attrs = f'type="{VTK_TYPES[data.dtype]}" Name="{name}"'
    if data.ndim == 2:
        attrs += f' NumberOfComponents="{data.shape[1]}"'
    if tuples:
        attrs += f' NumberOfTuples="{len(data)}"'
    fh.write(f'<DataArray {attrs} format="binary">\n'.encode())
    fh.write(_encoded(data, compression))
    fh.write(b"\n</DataArray>\n")


def write_vtu(path, points, point_data, field_data=None, comment=None, compression=None):
    """Write ``points`` (N, 3) as N vertex cells with ``point_data`` ({name: (N,) or (N, k)}) and
    ``field_data`` ({name: 1-D array}); ``comment`` goes in an XML comment; ``compression`` None,
    'zlib' or 'lzma'."""
    points = np.asarray(points, np.float64)
    n = len(points)
    compressor = f' compressor="{COMPRESSORS[compression][1]}"' if compression else ""
    order = "LittleEndian" if sys.byteorder == "little" else "BigEndian"  # arrays in native order
    with open(path, "wb") as fh:

        def text(line):
            fh.write(line.encode())

        text('<?xml version="1.0"?>\n')
        text(f'<VTKFile type="UnstructuredGrid" version="0.1" byte_order="{order}"{compressor}>\n')
        if comment:
            text(f"<!-- {comment.replace('--', '- -')} -->\n")
        text("<UnstructuredGrid>\n")
        if field_data:
            text("<FieldData>\n")
            for name, values in field_data.items():
                _array(fh, name, np.atleast_1d(values), compression, tuples=True)
            text("</FieldData>\n")
        text(f'<Piece NumberOfPoints="{n}" NumberOfCells="{n}">\n<Points>\n')
        _array(fh, "Points", points, compression)
        text("</Points>\n<Cells>\n")
        _array(fh, "connectivity", np.arange(n, dtype=np.int64), compression)
        _array(fh, "offsets", np.arange(1, n + 1, dtype=np.int64), compression)
        _array(fh, "types", np.full(n, VTK_VERTEX, np.uint8), compression)
        text("</Cells>\n<PointData>\n")
        for name, values in point_data.items():
            _array(fh, name, values, compression)
        text("</PointData>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n")
    return path
