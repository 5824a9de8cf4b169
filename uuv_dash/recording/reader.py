"""``read_recording``: one of our MCAP recordings back as the run's arrays.

A file that is not an MCAP, is cut short (no footer: the writer never finished) or is an MCAP
without our ``/uuv/state`` channel raises ``RecordingError`` with one line saying which.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uuv_dash.recording.state import decode

Array = np.ndarray
STATE_TOPIC, CONFIG_TOPIC, METRICS_TOPIC = "/uuv/state", "/uuv/config", "/uuv/metrics"


class RecordingError(ValueError):
    """A file that is not a readable uuv-dash recording."""


@dataclass(frozen=True)
class Change:
    """The config at time ``t`` (s) and its class (``start``, ``hot``, ``rebuild``,
    ``restart``), as the JSON dict of ``uuv_dash.config.to_dict``."""

    t: float
    change: str
    config: dict[str, Any]


@dataclass(frozen=True)
class Recording:
    """A run read back: ``arrays`` are ``state.decode``'s (one row per control period),
    ``configs`` the start config and every change, ``metrics`` the end's (None if the run was
    stopped before)."""

    arrays: dict[str, Any]
    configs: list[Change]
    metrics: dict[str, Any] | None = None
    topics: dict[str, str] = field(default_factory=dict)
    """Channel topic -> schema name."""

    @property
    def config(self) -> dict[str, Any]:
        """The config at the start."""
        return self.configs[0].config

    def __len__(self) -> int:
        return len(self.arrays["t"])


def read_recording(path: str | os.PathLike[str]) -> Recording:
    """The recording at ``path``; raises ``RecordingError`` (one line) for a file that is not
    one, and ``OSError`` for one that cannot be opened."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    name = os.fspath(path)
    with open(name, "rb") as f:
        try:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
            if summary is None:
                raise RecordingError(f"{name}: not a finished MCAP recording (no summary)")
            topics = {ch.topic: summary.schemas[ch.schema_id].name
                      for ch in summary.channels.values() if ch.schema_id in summary.schemas}
            if topics.get(STATE_TOPIC) != "uuv_dash.State":
                raise RecordingError(f"{name}: an MCAP file but not a uuv-dash recording "
                                     f"(no {STATE_TOPIC} channel of schema uuv_dash.State)")
            states: list[dict[str, Any]] = []
            configs: list[Change] = []
            metrics = None
            for _, channel, message in reader.iter_messages(
                    topics=[STATE_TOPIC, CONFIG_TOPIC, METRICS_TOPIC], log_time_order=True):
                doc = json.loads(message.data)
                if channel.topic == STATE_TOPIC:
                    states.append(doc)
                    continue
                if channel.topic == CONFIG_TOPIC:
                    configs.append(Change(float(doc["t"]), doc["change"], doc["config"]))
                else:
                    metrics = doc["metrics"]
        except RecordingError:
            raise
        except (McapError, EOFError, ValueError, KeyError, TypeError, IndexError,
                AttributeError, UnicodeDecodeError, OSError) as err:
            why = str(err).splitlines()[0] if str(err) else type(err).__name__
            raise RecordingError(f"{name}: not a readable uuv-dash recording "
                                 f"(cut short or corrupt: {why})") from None
    if not configs:
        raise RecordingError(f"{name}: a uuv-dash recording without its config")
    try:
        arrays = decode(states)
    except (KeyError, TypeError, ValueError, IndexError) as err:
        raise RecordingError(f"{name}: a state message lacks {err}") from None
    return Recording(arrays, configs, metrics, topics)
