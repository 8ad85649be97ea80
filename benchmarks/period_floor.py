"""The floor python-can ``virtual`` puts under the service's period: the same bus calls without the service.

``record(demo, plant_thread, periods, warmup)`` runs the service's period as bench_period.py times it and
keeps, per period, the frames the service's receives returned and the frames it sent (and how many
receives found the queue empty). ``replay(traffic)`` then makes exactly those python-can calls on a
private ``virtual`` channel with nothing else: a plant thread sends the period's received frames, the main
thread receives until the queue is empty (``_recv_internal(0)``, as ``CanBus.poll`` does) and sends the
period's frames (``send(msg, timeout=0.0)``, as ``CanBus.send`` does), timed with ``perf_counter_ns``.
What the service's period costs above that floor is the service's own work. Tooling, not RT-safe.
"""
from __future__ import annotations

import threading
import time

import can
import numpy as np


def record(demo, step_plant, periods: int, warmup: int, period_ns: int) -> list:
    """Per timed period (rx frames, tx frames, empty receives) of the service of ``demo`` driven like
    bench_period.bench_service (``step_plant()`` runs one plant period in its thread). Not RT-safe."""
    service, comp = demo.service, demo.comp
    cb = demo.io.bus
    recv, raw = cb._recv, cb.bus
    send = raw.send
    cur = [[], [], 0]

    def rec_recv(timeout):
        r = recv(timeout)
        if r[0] is None:
            cur[2] += 1
        else:
            cur[0].append(r[0])
        return r

    def rec_send(msg, timeout=None):
        cur[1].append(msg.__copy__() if hasattr(msg, "__copy__") else msg)
        return send(msg, timeout)
    cb._recv = rec_recv
    raw.send = rec_send
    traffic = []
    for k in range(warmup + periods):
        step_plant()
        comp.k = k
        cur[0], cur[1], cur[2] = [], [], 0
        service.read()
        service.update(k * period_ns, 1)
        service.enforce_limits()
        service.write()
        if k >= warmup:
            traffic.append((cur[0], cur[1], cur[2]))
    return traffic


def replay(traffic: list, channel: str) -> dict:
    """The python-can calls of ``traffic`` alone, the sender in another thread [us per period]. Not RT-safe."""
    plant = can.Bus(interface="virtual", channel=channel)
    svc = can.Bus(interface="virtual", channel=channel)
    go, done = threading.Event(), threading.Event()
    box = [None, False]

    def run():
        while True:
            go.wait()
            go.clear()
            if box[1]:
                return
            while plant._recv_internal(0.0)[0] is not None:   # the service's frames of the last period
                pass
            for m in box[0]:
                plant.send(m)
            done.set()
    th = threading.Thread(target=run, name="floor-plant", daemon=True)
    th.start()
    ri, sd = svc._recv_internal, svc.send
    clock = time.perf_counter_ns
    ts = np.zeros(len(traffic), dtype=np.int64)
    try:
        for j, (rx, tx, _) in enumerate(traffic):
            box[0] = rx
            go.set()
            done.wait()
            done.clear()
            t0 = clock()
            while ri(0.0)[0] is not None:
                pass
            for m in tx:
                sd(m, timeout=0.0)
            ts[j] = clock() - t0
    finally:
        box[1] = True
        go.set()
        th.join(5)
        plant.shutdown()
        svc.shutdown()
    n_rx = sum(len(rx) for rx, _, _ in traffic) / len(traffic)
    n_tx = sum(len(tx) for _, tx, _ in traffic) / len(traffic)
    return {"p50_us": round(float(np.percentile(ts, 50)) / 1e3, 2), "p99_us": round(float(np.percentile(ts, 99)) / 1e3, 2),
            "rx_per_period": round(n_rx, 2), "tx_per_period": round(n_tx, 2)}
