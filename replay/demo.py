"""The end-to-end demo behind ``gbe demo`` (all on bundled data).

1. load the shipped offline model (fit it if it is missing);
2. run the SUMO co-simulation (libsumo) on the bundled network, physics plant
   with an ageing drift (or SUMO's own Energy plant);
3. a producer thread encodes the telemetry as CAN frames with the project's DBC
   onto a python-can ``virtual`` bus (live streaming) and into a candump log;
4. the consumer decodes the bus (gbe-sim profile) -> segments -> every
   estimator kind side by side (the default ``imm``, the paper's RLS and Kalman
   filters; plus the offline model, never updated, for reference);
5. every few segments the router re-plans the remaining trip with the current
   coefficients of the default estimator;
6. summary table, candump log, estimates CSV and PNG plots in the out-directory.
"""

from __future__ import annotations

import csv
import logging
import math
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from gbe_filters.errors import DemoError, GbeError, InputError
from gbe_filters.files.atomic import save_figure

logger = logging.getLogger(__name__)

TRACKED = ("b0_1", "b2_3", "b_m1_1", "b0_3")
"""Sub-parameters plotted: rolling (``b_01``), drag (``b_23``), HVAC (``b_-11``), gravity (``b_03``)."""


def demo_estimators() -> tuple[str, ...]:
    """The estimators the demo runs side by side: every registered kind but the frozen prior."""
    from gbe_filters.filters.registry import estimator_kinds

    return tuple(k for k in estimator_kinds() if k != "none")


@dataclass
class DemoConfig:
    """Options of :func:`run_demo`."""

    out_dir: str | os.PathLike = "gbe-demo-out"
    plant: str = "physics"
    seed: int = 0
    duration_s: float | None = None
    ageing_per_km: float = 0.002
    temperature_c: float = 5.0
    mass_kg: float = 1100.0
    wind_speed_ms: float = 4.0
    wind_from: str = "N"
    replan_every: int = 10
    channel: str | None = None
    progress: bool = True


class _Stopped(Exception):
    """Raised in the producer when the consumer asks it to stop."""


@dataclass
class _Shared:
    """What the producer thread hands to the consumer."""

    frames_sent: int = 0
    done: threading.Event = field(default_factory=threading.Event)
    stop: threading.Event = field(default_factory=threading.Event)
    error: BaseException | None = None
    stats: dict = field(default_factory=dict)


def _cumulative_lengths(network, route: list[str]) -> np.ndarray:
    """Distance along ``route`` at the end of each of its edges (m)."""
    return np.cumsum([network.length_m[network.index(e)] for e in route])


def _producer(sim_cfg, bus, log_path: Path, shared: _Shared) -> None:
    from gbe_filters.drivers.candump import CandumpWriter
    from gbe_filters.drivers.sumo import SumoCosim

    from .canloop import CanLoop

    try:
        with SumoCosim(sim_cfg) as sim, CandumpWriter(log_path) as writer:
            loop = CanLoop(writer, decode=False, bus=bus)
            for tel in sim.telemetry():
                if shared.stop.is_set():  # the consumer failed or was interrupted: discard the log
                    raise _Stopped
                loop.feed(tel, sim.last_trace)
                shared.frames_sent = loop.frames
            shared.stats = dict(sim.stats)
    except _Stopped:
        pass
    except BaseException as exc:  # handed to the consumer, which reports it in one line
        shared.error = exc
    finally:
        shared.done.set()


def run_demo(cfg: DemoConfig) -> dict[str, Any]:
    """Run the demo; return its summary (also written as ``summary.json``)."""
    import can
    from tqdm import tqdm

    from gbe_filters.drivers.can_decode import DecoderConfig
    from gbe_filters.drivers.frames import LineStats
    from gbe_filters.drivers.pycan_log import frames_from_messages
    from gbe_filters.drivers.segmenter import Segmenter, SegmenterConfig
    from gbe_filters.drivers.sumo import SumoConfig
    from gbe_filters.drivers.sumo_net import bundled_net_path, bundled_route
    from gbe_filters.files.atomic import write_atomic
    from gbe_filters.filters.online import OnlineModel
    from gbe_filters.model.environment import Environment
    from gbe_filters.model.trace import TraceModel
    from gbe_filters.model.wind import parse_direction
    from gbe_filters.router import Network, Router

    from .tracker import CSV_COLUMNS, OnlineTracker

    t_start = time.perf_counter()
    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model, model_source = _load_model()
    env = Environment(cfg.temperature_c, cfg.mass_kg, cfg.wind_speed_ms, parse_direction(cfg.wind_from))
    route = bundled_route()
    step_s = 0.2
    sim_cfg = SumoConfig(
        plant=cfg.plant,
        seed=cfg.seed,
        ageing_per_km=cfg.ageing_per_km if cfg.plant == "physics" else 0.0,
        env=env,
        max_steps=None if cfg.duration_s is None else max(1, int(cfg.duration_s / step_s)),
        step_s=step_s,
    )
    network = Network.from_sumo(bundled_net_path())
    cum_len = _cumulative_lengths(network, route)
    router = Router(network, model, env)
    destination = route[-1]

    from .cmd_sumo import PLANT_DEFAULTS

    plant_kw = (
        {k: v for k, v in PLANT_DEFAULTS["sumo"].items() if v is not None} if cfg.plant == "sumo" else {}
    )
    trackers = {
        name: OnlineTracker(OnlineModel(model, estimator=name, **plant_kw)) for name in demo_estimators()
    }
    offline = OnlineModel(model, estimator="none")  # never updated: the "before" reference
    decoder = DecoderConfig(profile="gbe-sim").build()
    segmenter = Segmenter(SegmenterConfig(), TraceModel.from_model(model))

    channel = cfg.channel or f"gbe-demo-{os.getpid()}"
    rx = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    tx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    shared = _Shared()
    log_path = out / "drive.log"
    producer = threading.Thread(
        target=_producer, args=(sim_cfg, tx, log_path, shared), daemon=True, name="gbe-demo-producer"
    )
    rows: dict[str, list[dict]] = {n: [] for n in trackers}
    offline_pred: list[float] = []
    plans: list[dict] = []
    line_stats = LineStats()
    prev_t = -math.inf
    received = 0
    n_expected = int(cum_len[-1] // 500)
    bar = tqdm(total=n_expected, desc="segments", unit="seg", disable=not cfg.progress, leave=False)

    def replan(distance_m: float) -> None:
        k = int(np.searchsorted(cum_len, distance_m % cum_len[-1], side="right"))
        here = route[min(k, len(route) - 1)]
        router.update_model(next(iter(trackers.values())).current_model())  # the default estimator
        r = router.route(here, destination)
        plans.append(
            {
                "segment": len(offline_pred),
                "from_edge": here,
                "energy_j": r.energy_j,
                "energy_std_j": r.energy_std_j,
                "time_s": r.time_s,
                "distance_m": r.distance_m,
                "edges": list(r.edges),
                "_route": r,
            }
        )

    def consume(batch: list) -> None:
        nonlocal prev_t
        frames, _, prev_t = frames_from_messages(batch, received - len(batch), line_stats, prev_t)
        for seg in segmenter.push(decoder.decode(frames)):
            try:
                offline_pred.append(offline.predict(seg)[0])
            except InputError:
                offline_pred.append(math.nan)
            for name, tr in trackers.items():
                # one tracker per estimator, same segments; it keeps rows (keep_rows left True): never None
                rows[name].append(cast("dict[str, Any]", tr.process(seg)))
            bar.update(1)
            if len(offline_pred) % cfg.replan_every == 0:
                replan(segmenter.totals["distance_m"])

    replan(0.0)
    producer.start()
    batch: list = []
    try:
        while True:
            msg = rx.recv(timeout=0.05)
            if msg is not None:
                batch.append(msg)
                received += 1
                if len(batch) >= 2048:
                    consume(batch)
                    batch = []
                continue
            if batch:
                consume(batch)
                batch = []
            if shared.done.is_set() and rx.recv(timeout=0.0) is None:
                break
    except BaseException:
        shared.stop.set()
        raise
    finally:
        shared.done.wait(timeout=30)
        producer.join(timeout=30)
        rx.shutdown()
        tx.shutdown()
        bar.close()
    if shared.error is not None:
        if isinstance(shared.error, GbeError):
            raise shared.error
        raise DemoError(f"simulation failed: {type(shared.error).__name__}: {shared.error}") from None
    elapsed = time.perf_counter() - t_start

    logger.info("demo: %d segments, %d frames received in %.1f s", len(offline_pred), received, elapsed)
    summary = _summarize(
        cfg, rows, offline_pred, plans, segmenter, shared, received, line_stats, elapsed, model_source
    )
    _write_csv(
        out / "estimates.csv", rows, ("estimator",) + CSV_COLUMNS + ("offline_predicted_j",), offline_pred
    )
    summary["plots"] = _plots(out, rows, offline_pred, plans, network, model)
    summary["files"] = sorted(p.name for p in out.iterdir())
    import json

    write_atomic(out / "summary.json", json.dumps(summary, indent=1))
    summary["files"] = sorted(p.name for p in out.iterdir())
    return summary


def _load_model():
    from gbe_filters.errors import ModelFileError
    from gbe_filters.model.greybox import GreyBoxModel

    try:
        return GreyBoxModel.default(), "shipped default model"
    except (ModelFileError, FileNotFoundError):
        from gbe_filters.fit.training import fit_model

        return fit_model(), "fitted now (no shipped model)"


def _errors(pred: np.ndarray, meas: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.abs(pred - meas) / np.abs(meas)


def _summarize(
    cfg, rows, offline_pred, plans, segmenter, shared, received, line_stats, elapsed, model_source
) -> dict:
    from .tracker import WARMUP_SEGMENTS

    n = len(offline_pred)
    ref = next(iter(rows.values()))
    meas = np.array([r["measured_j"] for r in ref], dtype=float)
    used = (
        np.array([r["status"] == "updated" and bool(r["steady"]) for r in ref], dtype=bool)
        if n
        else np.zeros(0, bool)
    )
    after = np.arange(n) >= WARMUP_SEGMENTS
    sel = used & after
    off_err = _errors(np.array(offline_pred, dtype=float), meas)
    est = {}
    for name, rs in rows.items():
        e = _errors(np.array([r["predicted_j"] for r in rs], dtype=float), meas)
        est[name] = {
            "mean_abs_rel_error_after_warmup": float(np.nanmean(e[sel])) if sel.any() else None,
            "segments_updated": int(sum(r["status"] == "updated" for r in rs)),
        }
    first, last = plans[0], plans[-1]
    return {
        "plant": cfg.plant,
        "model": model_source,
        "segments": n,
        "segments_compared": int(sel.sum()),
        "error_before_updating": float(np.nanmean(off_err[sel])) if sel.any() else None,
        "estimators": est,
        "distance_m": segmenter.totals["distance_m"],
        "energy_out_j": segmenter.totals["energy_out_j"],
        "frames_sent": shared.frames_sent,
        "frames_received": received,
        "frames_lost": shared.frames_sent - received,
        "bad_frames": line_stats.to_dict()["total"],
        "frames_per_s": received / elapsed if elapsed > 0 else None,
        "elapsed_s": elapsed,
        "sim": shared.stats,
        "replans": len(plans),
        "route_first_plan": {k: v for k, v in first.items() if k != "_route"},
        "route_last_plan": {k: v for k, v in last.items() if k != "_route"},
        "environment": {
            "temperature_c": cfg.temperature_c,
            "mass_kg": cfg.mass_kg,
            "wind_speed_ms": cfg.wind_speed_ms,
            "wind_from": cfg.wind_from,
            "ageing_per_km": cfg.ageing_per_km,
        },
    }


def _write_csv(path: Path, rows, columns, offline_pred) -> None:
    import io

    from gbe_filters.files.atomic import write_atomic

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore")
    w.writeheader()
    for name, rs in rows.items():
        for r, off in zip(rs, offline_pred):
            w.writerow(
                {
                    **{k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()},
                    "estimator": name,
                    "offline_predicted_j": repr(float(off)),
                }
            )
    write_atomic(path, buf.getvalue())


def _plots(out: Path, rows, offline_pred, plans, network, model) -> list[str]:
    """prediction_error.png, sub_parameters.png, routes.png (matplotlib Figures: the backend is left alone)."""
    from matplotlib.figure import Figure

    from gbe_filters.model.greybox import PARAM_NAMES
    from gbe_filters.router.plot import plot_routes

    paths = []
    ref = next(iter(rows.values()))
    meas = np.array([r["measured_j"] for r in ref], dtype=float)
    used = np.array([r["status"] == "updated" and bool(r["steady"]) for r in ref], dtype=bool)
    seg = np.arange(1, len(ref) + 1)
    fig = Figure(figsize=(8, 4))
    ax = fig.subplots()
    ax.plot(
        seg[used],
        100 * _errors(np.array(offline_pred, dtype=float), meas)[used],
        "k.",
        ms=4,
        label="offline model (not updated)",
    )
    for k, (name, rs) in enumerate(rows.items()):
        e = 100 * _errors(np.array([r["predicted_j"] for r in rs], dtype=float), meas)[used]
        ax.plot(seg[used], e, ".", ms=3, color=f"C{k}")
        ax.plot(
            seg[used],
            np.cumsum(e) / np.arange(1, e.size + 1),
            "-",
            lw=1.5,
            color=f"C{k}",
            label=f"{name}: running mean (dots: each segment, predicted before its update)",
        )
    ax.set(
        xlabel="segment (500 m)",
        ylabel="|relative error| (%)",
        title="prediction error over segments (steady segments)",
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(out / "prediction_error.png")
    save_figure(fig, paths[-1])

    fig = Figure(figsize=(8, 4))
    ax = fig.subplots()
    th0 = model.theta["main"]
    styles = ("-", "--", ":", "-.")
    for k, (name, rs) in enumerate(rows.items()):
        for p in TRACKED:
            i = PARAM_NAMES.index(p)
            vals = np.array([r[f"theta_{p}"] for r in rs], dtype=float)
            ax.plot(
                seg,
                100 * (vals / th0[i] - 1),
                styles[TRACKED.index(p) % len(styles)],
                color=f"C{k}",
                label=f"{p} ({name})",
            )
    ax.set(xlabel="segment (500 m)", ylabel="change from offline value (%)", title="tracked sub-parameters")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    paths.append(out / "sub_parameters.png")
    save_figure(fig, paths[-1])

    routes = {"first plan": plans[0]["_route"], "last plan": plans[-1]["_route"]}
    paths.append(out / "routes.png")
    plot_routes(
        network, routes, paths[-1], title="eco-routes to the destination, re-planned as coefficients change"
    )
    return [str(p) for p in paths]


def format_summary(s: dict[str, Any]) -> str:
    """The summary table printed by ``gbe demo``."""
    pct = lambda x: "n/a" if x is None else f"{100 * x:.2f}%"  # noqa: E731
    f, last = s["route_first_plan"], s["route_last_plan"]
    lines = [
        f"gbe demo: plant {s['plant']}, model: {s['model']}",
        f"{'segments':<34}{s['segments']} ({s['segments_compared']} steady after warm-up compared)",
        f"{'distance / net battery energy':<34}{s['distance_m'] / 1e3:.2f} km / {s['energy_out_j'] / 3.6e6:.3f} kWh",
        f"{'model error before updating':<34}{pct(s['error_before_updating'])}  (offline model)",
    ]
    for name, e in s["estimators"].items():
        lines.append(
            f"{'model error after updating, ' + name:<34}{pct(e['mean_abs_rel_error_after_warmup'])}"
            f"  ({e['segments_updated']} updates)"
        )
    lines += [
        f"{'route, first plan':<34}{f['energy_j'] / 1e3:.1f} +- {f['energy_std_j'] / 1e3:.1f} kJ, {f['time_s']:.0f} s, "
        f"{f['distance_m'] / 1e3:.2f} km from {f['from_edge']}",
        f"{'route, last plan':<34}{last['energy_j'] / 1e3:.1f} +- {last['energy_std_j'] / 1e3:.1f} kJ, {last['time_s']:.0f} s, "
        f"{last['distance_m'] / 1e3:.2f} km from {last['from_edge']} ({s['replans']} plans)",
        f"{'CAN frames':<34}{s['frames_received']} received of {s['frames_sent']} sent, lost {s['frames_lost']}, "
        f"{s['frames_per_s']:.0f} frames/s",
        f"{'elapsed':<34}{s['elapsed_s']:.1f} s",
    ]
    return "\n".join(lines)
