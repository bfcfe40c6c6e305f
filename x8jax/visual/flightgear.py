"""A recorded flight streamed to FlightGear as native-FDM UDP packets (``FGNetFDM``).

This is the protocol JSBSim's FLIGHTGEAR output speaks, so FlightGear shows x8jax's aircraft
as it shows a JSBSim run: start FlightGear with its own flight model off and the packets in,

    fgfs --fdm=null --native-fdm=socket,in,50,,5550,udp

and stream with ``python -m experiments fly ... --flightgear 127.0.0.1:5550``. A packet is the
structure's version 24: 408 bytes in network (big-endian) byte order, doubles for longitude,
latitude and altitude, 4-byte floats and unsigned ints for the rest (`FIELDS` lists them in
order). x8jax flies over a flat Earth from ``start`` (latitude, longitude in degrees), so the
north and east offsets become geodetic angles on a sphere of the Earth's mean radius.
"""

from __future__ import annotations

import socket
import struct
import time

import numpy as np

VERSION = 24
EARTH_RADIUS_M = 6_371_000.0
FEET = 0.3048  # m per foot
KNOTS = 0.514444  # m/s per knot
DEFAULT_START = (37.6189, -122.3750)  # San Francisco, FlightGear's default airport
MAX_ENGINES, MAX_WHEELS, MAX_TANKS = 4, 3, 4
# (name, struct code, count), in the structure's order.
FIELDS = (
    ("version", "I", 1), ("padding", "I", 1),
    ("longitude", "d", 1), ("latitude", "d", 1), ("altitude", "d", 1),
    *((name, "f", 1) for name in ("agl", "phi", "theta", "psi", "alpha", "beta", "phidot",
                                  "thetadot", "psidot", "vcas", "climb_rate", "v_north",
                                  "v_east", "v_down", "v_wind_body_north", "v_wind_body_east",
                                  "v_wind_body_down", "A_X_pilot", "A_Y_pilot", "A_Z_pilot",
                                  "stall_warning", "slip_deg")),
    ("num_engines", "I", 1), ("eng_state", "I", MAX_ENGINES),
    *((name, "f", MAX_ENGINES) for name in ("rpm", "fuel_flow", "fuel_px", "egt", "cht",
                                            "mp_osi", "tit", "oil_temp", "oil_px")),
    ("num_tanks", "I", 1), ("fuel_quantity", "f", MAX_TANKS),
    ("num_wheels", "I", 1), ("wow", "I", MAX_WHEELS),
    *((name, "f", MAX_WHEELS) for name in ("gear_pos", "gear_steer", "gear_compression")),
    ("cur_time", "I", 1), ("warp", "i", 1), ("visibility", "f", 1),
    *((name, "f", 1) for name in ("elevator", "elevator_trim_tab", "left_flap", "right_flap",
                                  "left_aileron", "right_aileron", "rudder", "nose_wheel",
                                  "speedbrake", "spoilers")),
)
FORMAT = ">" + "".join(f"{count}{code}" for _, code, count in FIELDS)
SIZE = struct.calcsize(FORMAT)  # 408


def pack(values: dict) -> bytes:
    """One packet from ``values`` (field name -> number, or sequence for the arrays); every
    field not given is zero, the version is `VERSION`."""
    unknown = set(values) - {name for name, _, _ in FIELDS}
    if unknown:
        raise ValueError(f"unknown FGNetFDM field(s) {sorted(unknown)}")
    flat = []
    for name, code, count in FIELDS:
        value = VERSION if name == "version" else values.get(name, [0] * count)
        items = list(np.ravel(value))
        if len(items) != count:
            raise ValueError(f"FGNetFDM field {name} takes {count} value(s), got {len(items)}")
        flat += [int(v) if code in "Ii" else float(v) for v in items]
    return struct.pack(FORMAT, *flat)


def packets(record, surface_limit: float, start=DEFAULT_START, every: int = 1,
            unix_time: int | None = None) -> list:
    """The packets of every ``every``-th step of ``record`` (a host `x8jax.visual.flight.FlightRecord`,
    (steps, ...)); surfaces are normalised by ``surface_limit`` [rad]."""
    from x8jax.visual.render import flown_steps
    lat0, lon0 = np.deg2rad(start)
    now = int(time.time()) if unix_time is None else unix_time
    out = []
    for i in range(every - 1, flown_steps(record), every):
        north, east, down = np.asarray(record.position_ned[i], float)
        v_north, v_east, v_down = np.asarray(record.velocity_ned[i], float)
        air = np.asarray(record.velocity_ned[i] - record.wind_ned[i], float)
        phi, theta, psi = np.asarray(record.euler[i], float)
        p, q, r = np.asarray(record.rates[i], float)
        aileron, elevator = np.asarray(record.trajectory.surfaces[i], float) / surface_limit
        alpha, beta = np.asarray(record.alpha_beta[i], float)
        out.append(pack({
            "latitude": lat0 + north / EARTH_RADIUS_M,
            "longitude": lon0 + east / (EARTH_RADIUS_M * np.cos(lat0)),
            "altitude": -down, "agl": -down, "phi": phi, "theta": theta,
            "psi": np.mod(psi, 2 * np.pi), "alpha": alpha, "beta": beta, "phidot": p,
            "thetadot": q, "psidot": r, "vcas": float(record.airspeed[i]) / KNOTS,
            "climb_rate": -v_down / FEET, "v_north": v_north / FEET, "v_east": v_east / FEET,
            "v_down": v_down / FEET, "v_wind_body_north": air[0] / FEET,
            "v_wind_body_east": air[1] / FEET, "v_wind_body_down": air[2] / FEET,
            "num_engines": 1, "eng_state": [2, 0, 0, 0], "rpm": [6000.0, 0, 0, 0],
            "cur_time": now, "visibility": 10_000.0, "elevator": elevator,
            "left_aileron": aileron, "right_aileron": -aileron}))
    return out


def parse_address(text: str) -> tuple:
    """``HOST:PORT`` as ``(host, port)``; a clear error otherwise."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--flightgear {text!r}: expected HOST:PORT with a port from 1 to "
                         f"65535, e.g. 127.0.0.1:5550")
    return host, int(port)


def stream(record, address: str, surface_limit: float, dt: float = 0.01, rate_hz: float = 50.0,
           speed: float = 1.0, start=DEFAULT_START) -> int:
    """Send ``record`` to ``address`` (``HOST:PORT``) as UDP packets, ``rate_hz`` packets per
    second of flight time, paced to play ``speed`` times faster than real time; returns the
    number of packets sent."""
    host, port = parse_address(address)
    if rate_hz <= 0 or speed <= 0:
        raise ValueError(f"rate {rate_hz!r} Hz and speed {speed!r} must be positive")
    every = max(1, int(round(1.0 / (rate_hz * dt))))
    sent = packets(record, surface_limit, start, every)
    period = every * dt / speed
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        begin = time.perf_counter()
        for k, packet in enumerate(sent):
            delay = begin + k * period - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            sock.sendto(packet, (host, port))
    return len(sent)
