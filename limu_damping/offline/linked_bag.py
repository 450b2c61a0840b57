"""A processed bag read together with the input bag it references.

``limu-damping process`` writes the outputs only, and in metadata.yaml (``custom_data``,
:data:`~limu_damping.offline.process.PROCESSING_KEY`, ``inputs``) a reference to the bag it read:
its path (absolute and relative to the output) and a fingerprint (message count, first and last
message time). :func:`open_processed` opens the output and, when the inputs were not copied into it
(``--copy-inputs``), the referenced bag; :class:`LinkedBag` then reads each topic from whichever bag
has it, the output's own topics first. ``evaluate`` and ``report`` open bags through it, so truth
and raw IMU are found in the input bag.
"""
from __future__ import annotations

import heapq
import json
import os
from pathlib import Path
from typing import Any, Iterable, Iterator

from limu_damping.io.bag import BagReader, InputBagError

__all__ = ['LinkedBag', 'open_processed', 'input_reference', 'INPUTS_KEY']

#: key of the input reference in the processing metadata document
INPUTS_KEY = 'inputs'
_PROCESSING_KEY = 'limu_damping.processing'


def input_reference(reader: BagReader, out: str | Path, copied: bool) -> dict:
    """The reference ``process`` stores to its input bag (``reader``) in the output ``out``."""
    src = Path(reader.path).resolve()
    return {'copied': bool(copied), 'path': str(src),
            'relative_path': os.path.relpath(src, Path(out).resolve()),
            'message_count': int(reader.message_count), 'start_ns': int(reader.start_ns),
            'end_ns': int(reader.end_ns), 'topics': sorted(reader.topics)}


def _referenced_path(out: Path, ref: dict) -> Path | None:
    """The referenced bag: relative to the output first (both bags moved together), then absolute."""
    candidates = [out / ref['relative_path']] if ref.get('relative_path') else []
    candidates += [Path(ref['path'])] if ref.get('path') else []
    return next((c for c in candidates if (c / 'metadata.yaml').is_file()), None)


class LinkedBag:
    """The read interface of :class:`~limu_damping.io.bag.BagReader` over a processed bag and its
    input bag (``inputs`` may be None: the output alone)."""

    def __init__(self, output: BagReader, inputs: BagReader | None = None):
        self.output = output
        self.inputs = inputs

    # -- context --------------------------------------------------------------------------------
    def close(self) -> None:
        """Close both bags."""
        self.output.close()
        if self.inputs is not None:
            self.inputs.close()

    def __enter__(self) -> 'LinkedBag':
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- metadata -------------------------------------------------------------------------------
    @property
    def path(self) -> Path:
        return self.output.path

    @property
    def input_path(self) -> Path | None:
        """The input bag read through the reference (None: the output holds its inputs)."""
        return None if self.inputs is None else self.inputs.path

    @property
    def topics(self) -> dict:
        own = self.output.topics
        if self.inputs is None:
            return own
        return {**{t: i for t, i in self.inputs.topics.items() if t not in own}, **own}

    @property
    def custom_data(self) -> dict:
        return self.output.custom_data

    @property
    def start_ns(self) -> int:
        return min(b.start_ns for b in self._bags())

    @property
    def end_ns(self) -> int:
        return max(b.end_ns for b in self._bags())

    @property
    def message_count(self) -> int:
        return sum(b.message_count for b in self._bags())

    def _bags(self) -> list:
        return [self.output] + ([self.inputs] if self.inputs is not None else [])

    def owner(self, topic: str) -> BagReader:
        """The bag that holds ``topic`` (the output when neither does: its error names the topics)."""
        if topic in self.output.topics or self.inputs is None or topic not in self.inputs.topics:
            return self.output
        return self.inputs

    # -- reading ----------------------------------------------------------------------------------
    def raw_messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                     stop_ns: int | None = None) -> Iterator[tuple[str, str, int, bytes]]:
        """As :meth:`BagReader.raw_messages`, merged over both bags in log-time order."""
        topics = list(self.topics) if topics is None else list(topics)
        groups: dict[int, tuple[BagReader, list]] = {}
        for t in topics:
            bag = self.owner(t)
            groups.setdefault(id(bag), (bag, []))[1].append(t)
        iters = [bag.raw_messages(ts, start_ns, stop_ns) for bag, ts in groups.values()]
        if len(iters) == 1:
            yield from iters[0]
            return
        yield from heapq.merge(*iters, key=lambda m: m[2])

    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 stop_ns: int | None = None) -> Iterator[tuple[str, int, Any]]:
        """As :meth:`BagReader.messages`, merged over both bags."""
        from limu_damping.io.bag import TYPESTORE
        for topic, msgtype, t, raw in self.raw_messages(topics, start_ns, stop_ns):
            yield topic, t, TYPESTORE.deserialize_cdr(raw, msgtype)

    def __getattr__(self, name: str):
        # the per-topic readers (read_imu, read_vector3, read_records, ...): from the topic's bag
        if not name.startswith(('read_', 'iter_')):
            raise AttributeError(name)

        def per_topic(topic: str | None = None, *args, **kwargs):
            method = getattr(BagReader, name)
            if topic is None:                   # the reader's own default topic
                import inspect
                topic = inspect.signature(method).parameters['topic'].default
            return getattr(self.owner(topic), name)(topic, *args, **kwargs)
        return per_topic


def open_processed(path: str | Path) -> LinkedBag:
    """The bag ``path`` with the input bag its processing metadata references, if any.

    Raises
    ------
    InputBagError
        The referenced input bag is gone or is not the bag that was processed (one line, naming
        both and ``--copy-inputs``).
    """
    output = BagReader(path)
    try:
        text = output.custom_data.get(_PROCESSING_KEY)
        ref = (json.loads(text) if text else {}).get(INPUTS_KEY)
        if not ref or ref.get('copied', True):
            return LinkedBag(output)
        src = _referenced_path(Path(path).resolve(), ref)
        if src is None:
            raise InputBagError(f"processed bag {path} references its input bag {ref.get('path')}, "
                                "which is missing (move both bags together, or process with "
                                "--copy-inputs)")
        inputs = BagReader(src)
        if (inputs.message_count, inputs.start_ns) != (ref.get('message_count'), ref.get('start_ns')):
            inputs.close()
            raise InputBagError(f'processed bag {path}: its input bag {src} has changed since it '
                                f"was processed ({ref.get('message_count')} messages from "
                                f"{ref.get('start_ns')} ns expected)")
        return LinkedBag(output, inputs)
    except Exception:
        output.close()
        raise
