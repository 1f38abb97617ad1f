"""NI-DAQmx source (no ROS): continuous hardware-timed acquisition of one analog input channel
through NI's Python package ``nidaqmx``, read in blocks.

The task is one ``add_ai_voltage_chan`` (``<device>/<channel>``, terminal configuration, input
range ``min_v .. max_v`` of the reading) with a continuous sample clock at ``rate_hz`` (up to
50 kS/s, e.g. an NI 9239; the device may coerce the rate: the rate it reports is the one used).
The block loop reads ``block_samples`` per call (``read_many_sample`` of an
``AnalogSingleChannelReader``) and stamps sample k with ``start + k / rate``: ``start`` is the host
clock when the task started (most devices give no absolute time of sample 0), every later stamp
comes from the sample clock. The battery voltage is ``voltage_scale * reading + voltage_offset_v``
(a 1:10 divider in front of the ADC: scale 10).

A read that times out returns what arrived (NI-DAQmx reports the partial count); a buffer
overflow (the reader fell behind: samples lost) is counted, the task restarts and the clock
starts again. Where the NI-DAQmx driver is not installed, :meth:`NidaqmxSource.open` fails with
one line saying so and how to install it.

:class:`AcquisitionTask` is the interface of the NI task the loop uses; :class:`NiTask` is the
real one (nidaqmx). Tests put a deterministic sample generator behind the same interface.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from racecar_sim_ros.logs.sources.base import Block, SampleClock, Source, SourceError, check, finite

MAX_RATE_HZ = 50_000.0
TERMINAL_CONFIGS = ("DEFAULT", "RSE", "NRSE", "DIFF", "PSEUDO_DIFF")
#: NI-DAQmx error codes the block loop handles
TIMEOUT = -200284  # SAMPLES_NOT_YET_AVAILABLE: the read timed out (partial read)
OVERFLOW = (-200279, -200361)  # SAMPLES_NO_LONGER_AVAILABLE, INPUT_FIFO_OVERFLOW_2: samples lost
DRIVER_MISSING = ("nidaqmx: the NI-DAQmx driver is not installed on this machine (the nidaqmx Python package "
                  "is only its interface); install it with `python -m nidaqmx installdriver` (Windows, or a "
                  "Linux distribution NI supports; see https://www.ni.com/en/support/downloads/drivers/"
                  "download.ni-daq-mx.html), then configure again")


@dataclass
class NidaqmxConfig:
    """The task's settings (parameter names of the bridge: ``nidaqmx.<field>``)."""

    device: str = "cDAQ1Mod1"
    channel: str = "ai0"
    rate_hz: float = 50_000.0  # [Hz] sample clock
    min_v: float = -10.0  # [V] input range of the reading (before the divider)
    max_v: float = 10.0
    terminal_config: str = "DEFAULT"
    block_s: float = 0.1  # [s] of samples per read (block_samples = rate * block_s)
    buffer_s: float = 10.0  # [s] host buffer (samples the reader may fall behind by)
    voltage_scale: float = 1.0  # [1] battery voltage = scale * reading + offset
    voltage_offset_v: float = 0.0  # [V]

    def __post_init__(self) -> None:
        check("nidaqmx.device", self.device, bool(str(self.device).strip()), "must name the device, e.g. cDAQ1Mod1")
        check("nidaqmx.channel", self.channel, bool(str(self.channel).strip()), "must name the channel, e.g. ai0")
        finite("nidaqmx.rate_hz", self.rate_hz, 0.0, MAX_RATE_HZ, lo_open=True)
        finite("nidaqmx.min_v", self.min_v, -1000.0, 1000.0)
        finite("nidaqmx.max_v", self.max_v, -1000.0, 1000.0)
        check("nidaqmx.max_v", self.max_v, self.max_v > self.min_v, f"must be above nidaqmx.min_v = {self.min_v!r}")
        self.terminal_config = str(self.terminal_config).strip().upper()
        check("nidaqmx.terminal_config", self.terminal_config, self.terminal_config in TERMINAL_CONFIGS,
              f"allowed: {', '.join(TERMINAL_CONFIGS)}")
        finite("nidaqmx.block_s", self.block_s, 0.0, 10.0, lo_open=True)
        finite("nidaqmx.buffer_s", self.buffer_s, 0.0, 3600.0, lo_open=True)
        check("nidaqmx.buffer_s", self.buffer_s, self.buffer_s >= 2 * self.block_s,
              f"must hold at least two blocks (>= 2 x nidaqmx.block_s = {2 * self.block_s:g} s)")
        finite("voltage_scale", self.voltage_scale, 0.0, 1e6, lo_open=True)
        finite("voltage_offset_v", self.voltage_offset_v, -1e6, 1e6)

    @property
    def physical_channel(self) -> str:
        return f"{str(self.device).strip()}/{str(self.channel).strip()}"


class AcquisitionTask(Protocol):
    """What the block loop needs of an NI task: the sample rate it runs at, start/stop/close and the
    ``read_many_sample`` of nidaqmx's ``AnalogSingleChannelReader`` (fills ``data``, returns the
    count; raises ``nidaqmx.errors.DaqReadError`` with ``samps_per_chan_read`` on a timeout)."""

    rate_hz: float

    def start(self) -> None: ...

    def stop(self) -> None: ...

    def close(self) -> None: ...

    def read_many_sample(self, data: np.ndarray, number_of_samples_per_channel: int, timeout: float) -> int: ...


class NiTask:
    """The real task: nidaqmx.Task with one AI voltage channel on a continuous sample clock."""

    def __init__(self, cfg: NidaqmxConfig):
        try:
            import nidaqmx
            from nidaqmx.constants import AcquisitionType, TerminalConfiguration
            from nidaqmx.errors import DaqError, DaqNotFoundError
            from nidaqmx.stream_readers import AnalogSingleChannelReader
        except ImportError as e:
            raise SourceError(f"nidaqmx: the Python package nidaqmx is not installed ({e}); pip install nidaqmx, "
                              "then install the driver: python -m nidaqmx installdriver") from None
        try:
            self._task = nidaqmx.Task()
        except DaqNotFoundError:
            raise SourceError(DRIVER_MISSING) from None
        try:
            self._task.ai_channels.add_ai_voltage_chan(
                cfg.physical_channel, terminal_config=getattr(TerminalConfiguration, cfg.terminal_config),
                min_val=cfg.min_v, max_val=cfg.max_v)
            self._task.timing.cfg_samp_clk_timing(cfg.rate_hz, sample_mode=AcquisitionType.CONTINUOUS,
                                                  samps_per_chan=int(math.ceil(cfg.buffer_s * cfg.rate_hz)))
            self.rate_hz = float(self._task.timing.samp_clk_rate)  # as the device coerced it
            self._reader = AnalogSingleChannelReader(self._task.in_stream)
        except DaqError as e:
            self._task.close()
            raise SourceError(f"nidaqmx: channel {cfg.physical_channel} (nidaqmx.device / nidaqmx.channel, "
                              f"terminal {cfg.terminal_config}, range {cfg.min_v:g} .. {cfg.max_v:g} V, "
                              f"{cfg.rate_hz:g} Hz): {' '.join(str(e).split())}") from None

    def start(self) -> None:
        self._task.start()

    def stop(self) -> None:
        self._task.stop()

    def close(self) -> None:
        self._task.close()

    def read_many_sample(self, data, number_of_samples_per_channel, timeout):
        return self._reader.read_many_sample(data, number_of_samples_per_channel=number_of_samples_per_channel,
                                             timeout=timeout)


class NidaqmxSource(Source):
    """One NI-DAQmx analog input channel, read in blocks, stamped by its sample clock."""

    kind = "nidaqmx"

    def __init__(self, cfg: NidaqmxConfig, open_task: Callable[[NidaqmxConfig], AcquisitionTask] = NiTask):
        super().__init__()
        self.cfg = cfg
        self.channel = cfg.physical_channel
        self._open_task = open_task
        self.task: AcquisitionTask | None = None
        self.clock: SampleClock | None = None
        self._buf = np.empty(0)
        self._block = 0
        self._running = False

    def open(self) -> None:
        self.task = self._open_task(self.cfg)
        self.rate_hz = float(self.task.rate_hz)
        self.clock = SampleClock(self.rate_hz)
        self._block = max(1, int(round(self.cfg.block_s * self.rate_hz)))
        self._buf = np.empty(self._block, dtype=np.float64)

    def start(self) -> None:
        self.task.start()
        self.clock.restart(time.time_ns())  # sample 0: the task just started
        self._running = True

    def read(self, timeout_s: float) -> Block | None:
        """The next block (``block_samples``; fewer when the read timed out after ``block_s +
        timeout_s``)."""
        if not self._running:
            return None
        try:
            # a block takes block_s to acquire: wait that long plus timeout_s for it
            n = int(self.task.read_many_sample(self._buf, number_of_samples_per_channel=self._block,
                                               timeout=self.cfg.block_s + timeout_s))
        except Exception as e:  # nidaqmx.errors.DaqReadError / DaqError (the package may be absent in tests)
            code = getattr(e, "error_code", None)
            if code == TIMEOUT:
                n = int(getattr(e, "samps_per_chan_read", 0) or 0)  # what came before the timeout
                self.counts.add("read_timeouts")
            elif code in OVERFLOW:
                self.counts.add("overflows")
                self._restart()
                raise SourceError(f"nidaqmx {self.channel}: samples lost (buffer overflow, NI-DAQmx {code}): the "
                                  "reader fell behind; the task was restarted and its clock restarts") from None
            else:
                raise SourceError(f"nidaqmx {self.channel}: read failed ({type(e).__name__}: "
                                  f"{' '.join(str(e).split())})") from None
        if n <= 0:
            return None
        self.counts.add("samples_read", n)
        u = self._buf[:n] * self.cfg.voltage_scale + self.cfg.voltage_offset_v
        return Block(self.clock.take(n), u.copy(), None, 1.0 / self.rate_hz)

    def _restart(self) -> None:
        self.task.stop()
        self.task.start()
        self.clock.restart(time.time_ns())
        self.counts.add("restarts")

    def stop(self) -> None:
        if self._running:
            self._running = False
            self.task.stop()

    def close(self) -> None:
        self.stop()
        if self.task is not None:
            task, self.task = self.task, None
            task.close()

    def status(self) -> dict:
        d = super().status()
        d.update(device=self.cfg.device, terminal_config=self.cfg.terminal_config, block_samples=self._block,
                 range_v=f"{self.cfg.min_v:g}..{self.cfg.max_v:g}", voltage_scale=self.cfg.voltage_scale,
                 clock_start_ns=self.clock.start_ns if self.clock and self.clock.start_ns is not None else 0)
        return d
