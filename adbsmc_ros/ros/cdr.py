"""The hot messages as prepared CDR buffers: publish bytes, read received bytes at known offsets.

A codec is one message of a fixed layout — sensor_msgs/JointState (frame_id, names, array sizes),
std_msgs/Float64MultiArray (dimensions, size), rosgraph_msgs/Clock — laid out once as the CDR rclpy
writes (XCDR1 little endian, encapsulation ``00 01 00 00``, alignment relative to the payload; padding
zero here, unspecified in rclpy's): its values are numpy views into the buffer, a publish patches them
and sends ``publisher.publish(codec.to_bytes())``. A reader takes the buffers of a ``raw=True``
subscription: one whose layout bytes (size, encapsulation, frame_id, names, labels, counts — all but
values, stamps, tags and padding) are those of a known codec is read at that codec's offsets; any other
goes to rclpy's deserializer, and its layout is learned (at most :data:`MAX_LAYOUTS`) so that a
publisher with other names, order or sizes is fast from its next message on. Both give the same
values. test/unit/ros/test_cdr.py holds everything to ``rclpy.serialization``; docs/ros_graph.md ("The message
path in bytes"). Imports no node.
"""
from __future__ import annotations

import struct
from collections import namedtuple

import numpy as np

__all__ = ["ENCAPSULATION", "MAX_LAYOUTS", "JointStateCodec", "Float64MultiArrayCodec", "ClockCodec",
           "JointStateReader", "Float64MultiArrayReader", "Dim"]

#: XCDR1 (plain CDR) little endian, no options: what rclpy / Fast DDS write on this machine
ENCAPSULATION = b"\x00\x01\x00\x00"
#: layouts a reader learns from decoded messages (the oldest is forgotten first)
MAX_LAYOUTS = 8

#: one std_msgs/MultiArrayDimension of a codec's layout (read-only, duck-types the message's)
Dim = namedtuple("Dim", "label size stride")

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_NS = 1_000_000_000


class _Builder:
    """Lays out one CDR buffer field by field as rclpy (rmw_fastrtps) does; remembers which bytes identify
    the layout and which are padding.

    Fast-CDR aligns a sequence<float64>'s values to 8 only when it has some, while the size rclpy
    reserves for the buffer aligns after every such count: ``serialize_message`` returns a message with
    an empty float64 array with unwritten slack bytes at its end; DDS carries the written length only.
    """

    def __init__(self):
        self.buf = bytearray(ENCAPSULATION)
        # [start, end) ranges of the bytes that identify the layout (everything but values and padding),
        # grouped in blocks between two values
        self.blocks: list[list[list[int]]] = [[[0, 4]]]
        self.padding: list[int] = []  # offsets of the alignment bytes (zero here, anything in rclpy's)
        self.reserved = 0  # the payload size rclpy reserves (its estimate), laid out alongside

    def _pos(self) -> int:
        return len(self.buf) - 4  # alignment is relative to the payload, after the encapsulation

    def align(self, a: int) -> None:
        pad = -self._pos() % a
        self.padding.extend(range(len(self.buf), len(self.buf) + pad))
        self.buf += bytes(pad)
        self.reserved += -self.reserved % a

    def _put_fixed(self, data: bytes) -> None:
        start = len(self.buf)
        self.buf += data
        self.reserved += len(data)
        block = self.blocks[-1]
        if block and block[-1][1] == start:
            block[-1][1] = len(self.buf)
        else:
            block.append([start, len(self.buf)])

    def u32(self, v: int) -> None:
        self.align(4)
        self._put_fixed(_U32.pack(v))

    def variable(self, nbytes: int, align: int) -> int:
        """Room for a value the codec patches (a stamp, a tag, doubles); returns its offset."""
        self.align(align)
        off = len(self.buf)
        self.buf += bytes(nbytes)
        self.reserved += nbytes
        if self.blocks[-1]:
            self.blocks.append([])
        return off

    def string(self, s: str) -> None:
        data = s.encode("utf-8") + b"\x00"
        self.u32(len(data))
        self._put_fixed(data)

    def f64_sequence(self, n: int) -> int:
        """sequence<float64>: the count, then (values only) 8-alignment and the values; returns their offset."""
        self.u32(n)
        if n > 0:
            return self.variable(8 * n, 8)
        self.reserved += -self.reserved % 8  # reserved as if aligned, not written
        return len(self.buf)

    def finish(self) -> tuple[bytes, int]:
        """The buffer as written (what DDS carries) and the size rclpy reserves for it (serialize_message's)."""
        return bytes(self.buf), 4 + self.reserved


class _Codec:
    """A prepared buffer (8-byte aligned values) and the layout check of received buffers."""

    def _finish(self, b: _Builder) -> None:
        self.template, self.reserved_size = b.finish()
        self.size = len(self.template)  # as written and sent; serialize_message's buffer is reserved_size long
        # the message starts 4 bytes into an aligned numpy buffer, so that its doubles (payload offsets 8k) are aligned
        self._mem = np.zeros(self.size + 4, dtype=np.uint8)
        self._mem[4:] = np.frombuffer(self.template, dtype=np.uint8)
        self._msg = self._mem[4:]
        self.padding = tuple(b.padding)
        # per block: its whole span (one comparison when the sender's padding is ours: zero) and its ranges
        self._blocks = tuple((blk[0][0], blk[-1][1], tuple((s, e) for s, e in blk)) for blk in b.blocks if blk)

    def _f64(self, off: int, n: int) -> np.ndarray:
        return self._mem[4 + off:4 + off + 8 * n].view("<f8")

    def to_bytes(self) -> bytes:
        """The message as it stands, for ``Publisher.publish`` (which takes ``bytes``)."""
        return self._msg.tobytes()

    def matches(self, raw) -> bool:
        """``raw`` has this layout: its size (as sent, or as serialize_message reserves it), and equal
        outside the values, stamps, tags and padding."""
        n = len(raw)
        if n != self.size and n != self.reserved_size:
            return False
        t = self.template
        for start, end, ranges in self._blocks:
            if raw[start:end] == t[start:end]:
                continue
            if len(ranges) == 1:
                return False
            for s, e in ranges:  # rclpy leaves padding unwritten: compare around it
                if raw[s:e] != t[s:e]:
                    return False
        return True


_F8 = np.dtype("<f8")


_EMPTY = np.zeros(0)
_EMPTY.flags.writeable = False


def _read_f64(raw, off: int, n: int) -> np.ndarray:
    return np.frombuffer(raw, dtype=_F8, count=n, offset=off) if n else _EMPTY


class _Stamp:
    __slots__ = ("sec", "nanosec")

    def __init__(self, sec: int, nanosec: int):
        self.sec, self.nanosec = sec, nanosec


class _Header:
    __slots__ = ("stamp", "frame_id")

    def __init__(self, stamp: _Stamp, frame_id: str):
        self.stamp, self.frame_id = stamp, frame_id


class JointStateView:
    """A received JointState read in place: ``header.stamp.sec/nanosec``, ``header.frame_id``, ``name``
    (the codec's list: do not modify), ``position`` / ``velocity`` / ``effort`` (read-only float64
    views on the received bytes) — what the nodes read of a sensor_msgs/JointState."""

    __slots__ = ("header", "name", "position", "velocity", "effort")


class JointStateCodec(_Codec):
    """sensor_msgs/JointState with fixed ``names``, ``frame_id`` and array sizes (default: one value per
    name, as a robot's state). Write ``position`` / ``velocity`` / ``effort`` (float64 views) and
    :meth:`set_stamp`, publish :meth:`to_bytes`; :meth:`parse` reads a received buffer of this layout."""

    def __init__(self, names, frame_id: str = "", sizes: tuple[int, int, int] | None = None):
        self.names = [str(n) for n in names]
        self.frame_id = str(frame_id)
        n = len(self.names)
        self.sizes = (n, n, n) if sizes is None else tuple(int(s) for s in sizes)
        b = _Builder()
        self._stamp_off = b.variable(8, 4)
        b.string(self.frame_id)
        b.u32(len(self.names))
        for name in self.names:
            b.string(name)
        offs = [b.f64_sequence(s) for s in self.sizes]
        self._finish(b)
        self._offs = tuple(zip(offs, self.sizes))
        self.position, self.velocity, self.effort = (self._f64(o, s) for o, s in self._offs)
        # none empty: the three arrays lie in one run of doubles (a count and its padding, 8 bytes, between
        # two), read as one view on a received buffer and sliced
        self._span = (offs[0], (offs[2] - offs[0]) // 8 + self.sizes[2]) if min(self.sizes) > 0 else None
        self._slices = tuple(slice((o - offs[0]) // 8, (o - offs[0]) // 8 + s) for o, s in self._offs)

    @classmethod
    def like(cls, msg) -> "JointStateCodec":
        """The codec of a decoded message's layout (its frame_id, names and array sizes)."""
        return cls(msg.name, msg.header.frame_id, (len(msg.position), len(msg.velocity), len(msg.effort)))

    def set_stamp(self, t_ns: int) -> None:
        """header.stamp = ``t_ns`` [ns] ≥ 0."""
        _STAMP.pack_into(self._msg, self._stamp_off, t_ns // _NS, t_ns % _NS)

    def parse(self, raw) -> JointStateView | None:
        """``raw`` (a received CDR buffer) read at this layout's offsets, or None when it has another layout."""
        if not self.matches(raw):
            return None
        v = JointStateView()
        sec, nsec = _STAMP.unpack_from(raw, self._stamp_off)
        v.header = _Header(_Stamp(sec, nsec), self.frame_id)
        v.name = self.names
        if self._span is not None:
            run = _read_f64(raw, *self._span)
            sp, sv, se = self._slices
            v.position, v.velocity, v.effort = run[sp], run[sv], run[se]
        else:
            v.position, v.velocity, v.effort = (_read_f64(raw, o, s) for o, s in self._offs)
        return v


class _LayoutView:
    __slots__ = ("dim", "data_offset")


class Float64MultiArrayView:
    """A received Float64MultiArray read in place: ``layout.dim`` (the codec's :class:`Dim` tuple),
    ``layout.data_offset``, ``data`` (a read-only float64 view on the received bytes)."""

    __slots__ = ("layout", "data")


class Float64MultiArrayCodec(_Codec):
    """std_msgs/Float64MultiArray with fixed ``dims`` ((label, size, stride), …) and ``n`` values. Write
    ``data`` (a float64 view) and :attr:`data_offset` (e.g. a step tag), publish :meth:`to_bytes`;
    :meth:`parse` reads a received buffer of this layout."""

    def __init__(self, dims, n: int):
        self.dims = tuple(Dim(str(d[0]), int(d[1]), int(d[2])) for d in dims)
        self.n = int(n)
        b = _Builder()
        b.u32(len(self.dims))
        for d in self.dims:
            b.string(d.label)
            b.u32(d.size)
            b.u32(d.stride)
        self._offset_off = b.variable(4, 4)
        self._data_off = b.f64_sequence(self.n)
        self._finish(b)
        self.data = self._f64(self._data_off, self.n)
        self._offset_view = self._mem[4 + self._offset_off:8 + self._offset_off].view("<u4")

    @classmethod
    def like(cls, msg) -> "Float64MultiArrayCodec":
        """The codec of a decoded message's layout (its dimensions and size)."""
        return cls([(d.label, d.size, d.stride) for d in msg.layout.dim], len(msg.data))

    @property
    def data_offset(self) -> int:
        return int(self._offset_view[0])

    @data_offset.setter
    def data_offset(self, value: int) -> None:
        self._offset_view[0] = value

    def parse(self, raw) -> Float64MultiArrayView | None:
        """``raw`` read at this layout's offsets, or None when it has another layout."""
        if not self.matches(raw):
            return None
        lay = _LayoutView()
        lay.dim = self.dims
        lay.data_offset = _U32.unpack_from(raw, self._offset_off)[0]
        v = Float64MultiArrayView()
        v.layout = lay
        v.data = _read_f64(raw, self._data_off, self.n)
        return v


class ClockCodec(_Codec):
    """rosgraph_msgs/Clock: :meth:`set` the time [ns], publish :meth:`to_bytes`."""

    def __init__(self):
        b = _Builder()
        self._off = b.variable(8, 4)
        self._finish(b)

    def set(self, t_ns: int) -> None:
        _STAMP.pack_into(self._msg, self._off, t_ns // _NS, t_ns % _NS)


class _Reader:
    """Received CDR buffers of one message type: fast at a known layout, else rclpy's decoder (learning the layout)."""

    codec_type: type
    msg_type_name: str

    def __init__(self, codecs=(), learn: bool = True):
        self._by_size: dict[int, list] = {}
        self._order: list = []
        self.learn = learn
        self.fast = 0  # buffers read at a known layout
        self.decoded = 0  # buffers given to rclpy's deserializer
        self.failed = 0  # buffers rclpy's deserializer refused (read() returned None)
        for c in codecs:
            self.add(c)
        self._msg_type = None

    def add(self, codec) -> None:
        """Read buffers of ``codec``'s layout in place from now on (the oldest learned one goes beyond MAX_LAYOUTS)."""
        for size in {codec.size, codec.reserved_size}:
            self._by_size.setdefault(size, []).insert(0, codec)
        self._order.append(codec)
        if len(self._order) > MAX_LAYOUTS:
            old = self._order.pop(0)
            for size in {old.size, old.reserved_size}:
                self._by_size[size].remove(old)

    @property
    def layouts(self) -> int:
        return len(self._order)

    def _decode(self, raw):
        from rclpy.serialization import deserialize_message

        if self._msg_type is None:
            self._msg_type = self._type()
        try:
            msg = deserialize_message(raw, self._msg_type)
        except Exception:  # a malformed buffer from the network must not end the node
            self.failed += 1
            return None
        self.decoded += 1
        if self.learn and raw[:4] == ENCAPSULATION:
            try:
                codec = self.codec_type.like(msg)
            except (ValueError, UnicodeError):  # cannot be laid out here: stays on the decoder
                codec = None
            if codec is not None and codec.matches(raw):
                self.add(codec)
        return msg

    def read(self, raw):
        """The message in ``raw``: a view read in place (known layout), the rclpy message (another
        layout), or None when rclpy cannot decode it either (counted in ``failed``)."""
        for codec in self._by_size.get(len(raw), ()):
            view = codec.parse(raw)
            if view is not None:
                self.fast += 1
                return view
        return self._decode(raw)


class JointStateReader(_Reader):
    """sensor_msgs/JointState from ``raw=True`` subscriptions; ``names`` (optional): the layout expected
    first (a robot state: one value per name, frame_id ``frame_id``)."""

    codec_type = JointStateCodec

    def __init__(self, names=None, frame_id: str = "", learn: bool = True):
        super().__init__([JointStateCodec(names, frame_id)] if names is not None else (), learn)

    @staticmethod
    def _type():
        from sensor_msgs.msg import JointState

        return JointState


class Float64MultiArrayReader(_Reader):
    """std_msgs/Float64MultiArray from ``raw=True`` subscriptions; ``layouts``: (dims, n) expected first."""

    codec_type = Float64MultiArrayCodec

    def __init__(self, layouts=(), learn: bool = True):
        super().__init__([Float64MultiArrayCodec(d, n) for d, n in layouts], learn)

    @staticmethod
    def _type():
        from std_msgs.msg import Float64MultiArray

        return Float64MultiArray
