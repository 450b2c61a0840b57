"""Bulk MCAP paths on top of rosbags' own MCAP storage (rosbags 0.11.x internals).

rosbags' ``Writer.write`` costs ~8 µs per pre-serialized message here (~120k msg/s: a BytesIO and
five small writes per record, a Python tuple per index entry), i.e. 30 s for the 3.6 M IMU messages
of one simulated hour — most of the 36 s budget of the 100x-real-time target. Records of a fixed
size (Imu with a fixed frame_id) are laid out as one numpy array of MCAP Message records instead,
and
the chunk's message index is written from numpy arrays. Everything else (schemas, channels,
summary, metadata.yaml) stays rosbags' code, so the files are the ones rosbags writes.

Reading mirrors it: for one channel, the chunk's Message Index gives the record offsets; when all
records of the channel in a chunk have one length they are gathered with one fancy-index.

Both paths are tested byte-for-byte / value-for-value against rosbags' per-message path
(``test/test_bag.py``). If rosbags changes these internals, :func:`fast_path_available` turns false
and the callers fall back to the per-message path.
"""
from __future__ import annotations

import zlib
from collections import defaultdict
from io import BytesIO

import numpy as np
from rosbags.rosbag2 import Writer
from rosbags.rosbag2 import storage_mcap as _sm
from rosbags.rosbag2.enums import CompressionMode, StoragePlugin

# MCAP Message record: opcode u8, record length u64, channel u16, sequence u32, log_time u64,
# publish_time u64, data.
_MSG_HEAD = 1 + 8 + 2 + 4 + 8 + 8
_MSG_FIXED = _MSG_HEAD - 9            # the record length counts the bytes after opcode+length


def fast_path_available() -> bool:
    """True if the rosbags internals this module relies on are present."""
    return all(hasattr(_sm, name) for name in
               ('McapWriter', 'PendingChunk', 'write_record', 'write_uint16', 'write_uint32',
                'write_uint64', 'decompress', 'deserialize_uint32'))


class _BulkMcapWriter(_sm.McapWriter):
    """rosbags' McapWriter with numpy-built message records and message index."""

    chunk_bytes = 4 * 2**20

    def __init__(self, path, compression):
        super().__init__(path, compression)
        # Per pending chunk: single writes keep rosbags' (ts, offset) tuples in chunk.msgs,
        # bulk writes keep (ts array, offset array) here.
        self._bulk: dict[int, list[tuple[np.ndarray, np.ndarray]]] = defaultdict(list)

    def write(self, connection, timestamp, data):
        """One message: the record rosbags writes, index entry as rosbags keeps it."""
        ch = self.chunk
        self.message_start_time = min(timestamp, self.message_start_time)
        self.message_end_time = max(timestamp, self.message_end_time)
        self.channel_stats[connection.id] += 1
        ch.message_start_time = min(timestamp, ch.message_start_time)
        ch.message_end_time = max(timestamp, ch.message_end_time)
        ch.msgs[connection.id].append((timestamp, ch.bio.tell()))
        ch.bio.write(b'\x05' + (_MSG_FIXED + len(data)).to_bytes(8, 'little')
                     + connection.id.to_bytes(2, 'little') + bytes(4)
                     + timestamp.to_bytes(8, 'little') * 2)
        ch.bio.write(data)
        if ch.bio.tell() >= self.chunk_bytes:
            self.close_chunk()

    def write_many(self, connection, timestamps: np.ndarray, records: np.ndarray) -> None:
        """Append n records of equal size; splits across chunks at ``chunk_bytes``."""
        n, size = records.shape
        rec_len = _MSG_HEAD + size
        start = 0
        while start < n:
            room = max(1, (self.chunk_bytes - self.chunk.bio.tell()) // rec_len)
            stop = min(n, start + room)
            self._append(connection.id, timestamps[start:stop], records[start:stop], rec_len)
            start = stop
            if self.chunk.bio.tell() >= self.chunk_bytes:
                self.close_chunk()

    def _append(self, cid: int, ts: np.ndarray, data: np.ndarray, rec_len: int) -> None:
        m = ts.shape[0]
        ts_u = ts.astype('<u8')
        buf = np.empty((m, rec_len), np.uint8)
        buf[:, 0] = 0x05
        buf[:, 1:9] = np.frombuffer(np.uint64(rec_len - 9).astype('<u8').tobytes(), np.uint8)
        buf[:, 9:11] = np.frombuffer(np.uint16(cid).astype('<u2').tobytes(), np.uint8)
        buf[:, 11:15] = 0                            # sequence: unused, as in rosbags
        tsb = ts_u.view(np.uint8).reshape(m, 8)
        buf[:, 15:23] = tsb                          # log time
        buf[:, 23:31] = tsb                          # publish time
        buf[:, 31:] = data
        base = self.chunk.bio.tell()
        self.chunk.bio.write(buf.data)
        self._bulk[cid].append((ts.astype(np.int64), base + rec_len * np.arange(m, dtype=np.int64)))
        t_min, t_max = int(ts.min()), int(ts.max())
        self.message_start_time = min(t_min, self.message_start_time)
        self.message_end_time = max(t_max, self.message_end_time)
        self.channel_stats[cid] += m
        self.chunk.message_start_time = min(t_min, self.chunk.message_start_time)
        self.chunk.message_end_time = max(t_max, self.chunk.message_end_time)

    def close_chunk(self) -> None:
        """Rosbags' close_chunk with the message index built from arrays (sorted by log time)."""
        w64, w32, w16 = _sm.write_uint64, _sm.write_uint32, _sm.write_uint16
        rec = BytesIO()
        w64(rec, self.chunk.message_start_time)
        w64(rec, self.chunk.message_end_time)
        w64(rec, self.chunk.bio.tell())
        w32(rec, 0)
        compressed = self.compressor(self.chunk.bio.getvalue())
        _sm.write_string(rec, self.compression)
        w64(rec, len(compressed))
        rec.write(compressed)
        chunk_start = self.bio.tell()
        _sm.write_record(self.bio, 0x06, rec)
        chunk_end = self.bio.tell()

        offsets: list[tuple[int, int]] = []
        for cid in sorted(set(self.chunk.msgs) | set(self._bulk)):
            parts = list(self._bulk.get(cid, []))
            singles = self.chunk.msgs.get(cid)
            if singles:
                parts.append(tuple(np.array(col, np.int64) for col in zip(*singles)))
            ts = np.concatenate([p[0] for p in parts])
            off = np.concatenate([p[1] for p in parts])
            order = np.argsort(ts, kind='stable')    # MCAP readers expect log-time order
            entries = np.empty((ts.size, 2), '<u8')
            entries[:, 0] = ts[order]
            entries[:, 1] = off[order]
            offsets.append((cid, self.bio.tell()))
            rec = BytesIO()
            w16(rec, cid)
            w32(rec, entries.nbytes)
            rec.write(entries.data)
            _sm.write_record(self.bio, 0x07, rec)

        rec = BytesIO()
        w64(rec, self.chunk.message_start_time)
        w64(rec, self.chunk.message_end_time)
        w64(rec, chunk_start)
        w64(rec, chunk_end - chunk_start)
        w32(rec, len(offsets) * 10)
        for cid, offset in offsets:
            w16(rec, cid)
            w64(rec, offset)
        w64(rec, self.bio.tell() - chunk_end)
        _sm.write_string(rec, self.compression)
        w64(rec, len(compressed))
        w64(rec, self.chunk.bio.tell())
        self.chunks.append(rec)
        self.chunk = _sm.PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))
        self._bulk = defaultdict(list)


class BulkWriter(Writer):
    """rosbags ``Writer`` (MCAP) with :meth:`write_many` for arrays of equal-size records."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _BulkMcapWriter}

    def write_many(self, connection, timestamps: np.ndarray, records: np.ndarray) -> None:
        """Write ``records[i]`` (uint8 rows) at ``timestamps[i]`` (int64 ns) on ``connection``."""
        if not self.storage:
            raise RuntimeError('Bag was not opened.')
        if connection not in self.connections:
            raise RuntimeError(f'unknown connection {connection!r}')
        if self.compression_mode == CompressionMode.MESSAGE:
            raise RuntimeError('bulk writing does not support per-message compression')
        timestamps = np.asarray(timestamps, np.int64)
        if timestamps.size == 0:
            return
        if records.ndim != 2 or records.shape[0] != timestamps.size:
            raise ValueError('records must be (n, size) with one row per timestamp')
        self.storage.write_many(connection, timestamps, np.ascontiguousarray(records, np.uint8))
        self.counts[connection.id] += int(timestamps.size)
        self.min_timestamp = min(int(timestamps.min()), self.min_timestamp)
        self.max_timestamp = max(int(timestamps.max()), self.max_timestamp)


class NotBulk(Exception):
    """The bulk path does not apply (no chunk index, records of different sizes): fall back."""


def _read_chunk(bio, c, crc: int, buffer: list | None):
    """The uncompressed bytes of chunk ``c`` (as rosbags' ``decompress``), read into the reused
    array ``buffer[0]`` when ``buffer`` is given and the chunk is stored uncompressed: a fresh
    4 MB object per chunk would cost ~1.4 GB of new pages per hour of 1 kHz Imu, each zeroed by the
    kernel, which here takes longer than decoding them."""
    if buffer is None or c.compression or c.compressed_size != c.uncompressed_size:
        return np.frombuffer(_sm.decompress(_sm.read_exact(bio, c.compressed_size), c.compression,
                                            c.uncompressed_size, crc), np.uint8)
    size = c.compressed_size
    if buffer[0] is None or buffer[0].size < size:
        buffer[0] = np.empty(max(size, 2 * (0 if buffer[0] is None else buffer[0].size)), np.uint8)
    buf = buffer[0][:size]
    pos = bio.tell()
    got = bio.readinto(memoryview(buf))
    if got != size:
        raise _sm.ReaderError(f'Truncated record at offset {pos}: expected {size} bytes, got {got}.')
    if crc and zlib.crc32(buf) != crc:
        raise _sm.ReaderError('Chunk checksum mismatch.')
    return buf


#: a channel with fewer records than one per this many bytes of an uncompressed chunk (GPS among
#: 1 kHz Imu) has only its own records read, not the whole chunk
_SPARSE_BYTES = 4096


def _read_records_only(bio, size: int, off, buffer: list | None):
    """A chunk-sized array in which only the records at ``off`` (offsets in the uncompressed chunk,
    sorted; ``bio`` at the chunk's data) are read: the rest stays unset and untouched (no pages)."""
    if buffer is None:
        buf = np.empty(size, np.uint8)
    else:
        if buffer[0] is None or buffer[0].size < size:
            buffer[0] = np.empty(size, np.uint8)
        buf = buffer[0][:size]
    start = bio.tell()
    for o in off.tolist():
        if o + 9 > size:
            raise ValueError('message offsets point past the chunk (damaged file?)')
        bio.seek(start + o)
        if bio.readinto(memoryview(buf[o:o + 9])) != 9:
            raise ValueError('message record is truncated (damaged file?)')
        end = o + 9 + int.from_bytes(buf[o + 1:o + 9].tobytes(), 'little')
        if end > size:
            raise ValueError('message record runs past the chunk (damaged file?)')
        if bio.readinto(memoryview(buf[o + 9:end])) != end - o - 9:
            raise ValueError('message record is truncated (damaged file?)')
    return buf


def iter_channel_records(mcap_reader, channel_id: int, reuse_buffer: bool = False):
    """Yield ``(log_t_ns (m,) int64, records (m, size) uint8 view)`` per run of records of one
    channel, chunk by chunk in file order (constant memory: one decompressed chunk at a time).
    With ``reuse_buffer`` the records are views into one buffer that the next chunk overwrites
    (for a caller that copies or decodes each block before asking for the next).

    Raises
    ------
    NotBulk
        No chunk index, or the channel's records differ in size.
    ValueError
        Damaged file (index pointing outside the chunk or at other records).
    """
    chunks = [c for c in mcap_reader.chunks if c.channel_count.get(channel_id, 0)]
    if not mcap_reader.chunks:
        raise NotBulk('no chunk index')
    bio = mcap_reader.bio
    size = None
    buffer = [None] if reuse_buffer else None
    for c in chunks:
        idx_off = c.message_index_offsets.get(channel_id)
        if idx_off is None:
            raise NotBulk('no message index')
        bio.seek(idx_off)
        head = bio.read(15)
        if len(head) != 15 or head[0] != 0x07:
            raise ValueError('message index record is damaged (truncated file?)')
        nbytes = int.from_bytes(head[11:15], 'little')
        entries = np.frombuffer(bio.read(nbytes), '<u8')
        if entries.size * 8 != nbytes:
            raise ValueError('message index record is truncated')
        entries = entries.reshape(-1, 2)
        bio.seek(c.chunk_start_offset + 9 + 24)
        crc = _sm.deserialize_uint32(_sm.read_exact(bio, 4))[0]
        bio.seek(c.chunk_start_offset + 9 + 40 + len(c.compression))
        off = np.sort(entries[:, 1].astype(np.int64))
        if off.size == 0:
            continue
        if (not crc and not c.compression and c.compressed_size == c.uncompressed_size
                and off.size * _SPARSE_BYTES < c.uncompressed_size):
            buf = _read_records_only(bio, c.uncompressed_size, off, buffer)
        else:
            buf = _read_chunk(bio, c, crc, buffer)
        if off.max() + _MSG_HEAD > buf.size:
            raise ValueError('message offsets point past the chunk (damaged file?)')
        rec_len = int(buf[off[0] + 1:off[0] + 9].view('<u8')[0]) + 9
        this_size = rec_len - _MSG_HEAD
        if this_size < 0:
            raise ValueError('message record length is invalid (damaged file?)')
        if size is None:
            size = this_size
        elif size != this_size:
            raise NotBulk('records of different sizes')
        # Records written in bulk sit back to back: take each run of equal stride as one
        # reshaped view instead of an (n, size) fancy index.
        breaks = np.flatnonzero(np.diff(off) != rec_len) + 1
        for run in np.split(off, breaks):
            start, count = int(run[0]), run.size
            if start + count * rec_len > buf.size:
                raise ValueError('message record runs past the chunk (damaged file?)')
            view = buf[start:start + count * rec_len].reshape(count, rec_len)
            if not np.all(view[:, 0] == 0x05):
                raise ValueError('message index does not point at message records (damaged file?)')
            lens = np.ascontiguousarray(view[:, 1:9]).view('<u8').reshape(-1)
            if not np.all(lens == rec_len - 9):
                raise NotBulk('records of different sizes')
            chans = np.ascontiguousarray(view[:, 9:11]).view('<u2').reshape(-1)
            if not np.all(chans == channel_id):
                raise ValueError('message index points at another channel (damaged file?)')
            log_t = np.ascontiguousarray(view[:, 15:23]).view('<u8').reshape(-1).astype(np.int64)
            yield log_t, view[:, _MSG_HEAD:]


def read_channel_records(mcap_reader, channel_id: int):
    """All records of one channel of an indexed MCAP file as arrays, or None if not possible.

    Parameters
    ----------
    mcap_reader : rosbags.rosbag2.storage_mcap.McapReader
        An opened reader (its chunk index is read at open).
    channel_id : int
        Channel id in that file.

    Returns
    -------
    tuple (log_t_ns (n,) int64, records (n, size) uint8) sorted by log time, or ``None`` when the
    file has no chunk index or the channel's records differ in size (caller falls back).
    """
    try:
        parts = list(iter_channel_records(mcap_reader, channel_id))
    except NotBulk:
        return None
    if not parts:
        return np.zeros(0, np.int64), np.zeros((0, 0), np.uint8)
    ts = np.concatenate([p[0] for p in parts])
    rec = np.concatenate([p[1] for p in parts])
    if ts.size > 1 and np.any(np.diff(ts) < 0):     # bags written in time order skip the copy
        order = np.argsort(ts, kind='stable')
        ts, rec = ts[order], rec[order]
    return ts, rec
