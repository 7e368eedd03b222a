"""The recording engine: Zenoh callbacks enqueue, one writer thread classifies, writes, syncs and rotates.

    rec = Recorder(RecorderConfig(out_dir=Path("runs/rec")))
    rec.start()
    bus.subscribe_history("dlo/**", rec.on_sample, rec.on_miss)   # cheap: a timestamp and a queue put
    ...
    rec.stop()                                     # drains the queue, finishes the file
    print(rec.summary())

The queue is unbounded on purpose: blocking Zenoh's receive thread would stall the session (and with a
1 s lease, lose it); a burst is absorbed in memory and written as fast as the disk allows.

Samples the publishers still cache are delivered again to a recorder that starts (or restarts after a
crash) and after a bus outage: a restarted recorder may write a message the previous one already wrote
(same bytes, same `sequence`). What is neither received nor recovered becomes a gap record.
"""

from __future__ import annotations

import logging
import os
import queue
import socket
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Callable

import zenoh
import zenoh.ext

from services.recorder.config import RecorderConfig
from services.recorder.mcap_file import PART_SUFFIX, McapFile
from services.recorder.gaps import GapTracker
from services.recorder.records import Entry, classify, gap_entry

log = logging.getLogger("dlo.recorder")
_STOP = object()


class Recorder:
    def __init__(self, config: RecorderConfig, metadata: dict[str, str] | None = None):
        self.config = config
        self.metadata = {"keys": config.keys, "host": socket.gethostname(), "pid": str(os.getpid()), **(metadata or {})}
        self.files: list[Path] = []
        self.counts: Counter[str] = Counter()
        self.invalid_bytes = 0
        self.invalid_dropped = 0
        """invalid payloads past the quota: counted, not written"""
        self.error: BaseException | None = None
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="recorder-writer")
        self._file: McapFile | None = None
        self._on_error: Callable[[BaseException], None] | None = None
        self._gaps = GapTracker(settle_s=config.flush_interval_s)
        self._gaps_lock = threading.Lock()  # Zenoh's threads report samples and misses, the writer asks what is due

    # -- producer side (any thread) --

    def on_sample(self, sample: zenoh.Sample) -> None:
        """Zenoh subscriber callback: stamp the receive time and enqueue, nothing else."""
        receive_ns, key, sn = time.time_ns(), str(sample.key_expr), 0
        info = sample.source_info
        if info is not None and info.source_sn is not None:
            sn = info.source_sn
            with self._gaps_lock:
                gap = self._gaps.seen(str(info.source_id), key, sn)
            if gap is not None:
                self._queue.put(gap_entry(gap, receive_ns))
        self._queue.put((receive_ns, key, sample.payload.to_bytes(), sn))

    def on_miss(self, miss: zenoh.ext.Miss) -> None:
        """Sample-miss callback: `miss.nb` samples of `miss.source` are lost for good."""
        log.warning("missed %d samples of %s", miss.nb, miss.source)
        with self._gaps_lock:
            self._gaps.missed(str(miss.source), miss.nb, time.monotonic())

    def ingest(self, key: str, payload: bytes, receive_ns: int | None = None) -> None:
        self._queue.put((receive_ns or time.time_ns(), key, payload, 0))

    # -- control --

    def start(self, on_error: Callable[[BaseException], None] | None = None) -> None:
        """Open the first file and start the writer thread; `on_error` is called if writing fails."""
        self._on_error = on_error
        self.config.out_dir.mkdir(parents=True, exist_ok=True)
        self._file = self._open()
        self._thread.start()

    def stop(self) -> None:
        """Write everything enqueued so far, finish the file and stop the writer thread."""
        if self._thread.is_alive():
            self._queue.put(_STOP)
            self._thread.join()

    @property
    def backlog(self) -> int:
        """Samples received but not yet written (approximate)."""
        return self._queue.qsize()

    @property
    def current_path(self) -> Path | None:
        return self._file.part_path if self._file else None

    # -- writer thread --

    def _open(self) -> McapFile:
        index, started = len(self.files), time.strftime("%Y%m%d-%H%M%S")
        while True:
            final = self.config.out_dir / f"{self.config.prefix}-{started}-{index:03d}.mcap"
            if not final.exists() and not final.with_name(final.name + PART_SUFFIX).exists():
                break
            index += 1
        return McapFile(final, self.config.chunk_bytes, {**self.metadata, "file_index": str(len(self.files))})

    def _rotate(self) -> None:
        self.files.append(self._file.finish())
        self._file = self._open()
        log.info("rotated to %s", self._file.part_path)

    def _write(self, item: tuple[int, str, bytes, int] | Entry) -> None:
        entry = item if isinstance(item, Entry) else classify(item[1], item[2], item[0], item[3])
        if entry.invalid:
            if self.invalid_bytes + len(entry.data) > self.config.invalid_quota_bytes:
                if not self.invalid_dropped:
                    log.warning("invalid payloads reached the quota of %g MB: further ones are counted, not written "
                                "(valid messages are all written)", self.config.invalid_quota_mb)
                self.invalid_dropped += 1
                return
            self.invalid_bytes += len(entry.data)
        self._file.write(entry)
        self.counts[entry.topic] += 1

    def _run(self) -> None:
        cfg = self.config
        next_sync = time.monotonic() + cfg.flush_interval_s
        try:
            while True:
                try:
                    item = self._queue.get(timeout=max(0.0, next_sync - time.monotonic()))
                except queue.Empty:
                    item = None
                if item is _STOP:
                    break
                if item is not None:
                    self._write(item)
                now = time.monotonic()
                if now >= next_sync:
                    with self._gaps_lock:
                        due = self._gaps.due(now)
                    for gap in due:
                        self._write(gap_entry(gap, time.time_ns()))
                    self._file.sync()
                    next_sync = max(next_sync + cfg.flush_interval_s, now)
                if self._file.age_s >= cfg.max_file_s or self._file.size_estimate_bytes >= cfg.max_file_bytes:
                    self._rotate()
            while True:  # whatever raced in after the stop request
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    break
                if item is not _STOP:
                    self._write(item)
            self.files.append(self._file.finish())
            self._file = None
        except BaseException as e:  # noqa: BLE001 - disk full, permissions: report, leave the .part for recover
            self.error = e
            log.exception("recording failed; %s can be recovered with `dlo record recover`", self.current_path)
            if self._on_error:
                self._on_error(e)

    # -- report --

    def summary(self) -> str:
        width = max([len(t) for t in self.counts] + [len("channel")])
        lines = [f"{'channel':<{width}}  messages"]
        lines += [f"{topic:<{width}}  {n}" for topic, n in sorted(self.counts.items())]
        lines.append(f"{'total':<{width}}  {sum(self.counts.values())}")
        if self.invalid_dropped:
            lines.append(f"invalid payloads not written (quota of {self.config.invalid_quota_mb:g} MB reached): "
                         f"{self.invalid_dropped}")
        if len(self.files) > 1:
            lines.append(f"files: {len(self.files)} in {self.config.out_dir}")
        if self.files:
            lines.append(f"final file: {self.files[-1]}")
        if self.error is not None:
            lines.append(f"FAILED: {type(self.error).__name__}: {self.error}; unfinished file {self.current_path}")
        return "\n".join(lines)
