"""Our X8 as a JSBSim aircraft, generated from `X8Params`.

Every number in the XML comes from the parameter pytree, written in JSBSim's native units (ft,
slug, lbf) with exact conversions so that JSBSim's own rounded unit constants never enter. The
model mirrors `x8jax`: wind-axis forces (DRAG/SIDE/LIFT, full wind-to-body rotation), body
moments about the CG, thrust as an external body force at the CG, and the flight-control chain
gain -> Tustin second-order filter -> (rate limit) -> clip for each surface and a Tustin lag for
the throttle.

Two Earths (``earth``):

* ``flat`` -- a "nearly flat" planet: a sphere 1000 times the Earth's radius, not rotating, no
  J2, GM chosen for 9.80665 m/s^2 at its surface. JSBSim's equations then reduce to a flat-earth
  model to about 1e-7.
* ``wgs84`` -- JSBSim's default rotating WGS84 Earth with J2 gravity (the paper's setting).
"""

from __future__ import annotations

import math
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from x8jax.sim.params import FT, LBF, X8Params

EARTHS = ("flat", "wgs84")
AIRCRAFT = "x8"

SLUG = LBF / FT  # kg per slug (1 lbf s^2 / ft)
SLUG_FT2 = SLUG * FT * FT  # kg m^2 per slug ft^2
JSBSIM_SLUG_TO_LB = 32.174049  # JSBSim turns <emptywt unit="LBS"> into slugs with this

# The nearly flat planet.
FLAT_RADIUS = 1000.0 * 6378137.0  # m
FLAT_SURFACE_GRAVITY = 9.80665  # m/s^2
FLAT_GM = FLAT_SURFACE_GRAVITY * FLAT_RADIUS**2  # m^3/s^2

# Property names of the flight-control chain.
COMMANDS = ("fcs/x8/aileron-cmd", "fcs/x8/elevator-cmd", "fcs/x8/throttle-cmd")
SURFACE_POSITIONS = ("fcs/x8/aileron-pos-rad", "fcs/x8/elevator-pos-rad")
THROTTLE_POSITION = "fcs/x8/throttle-pos"


def check_earth(earth: str) -> str:
    if earth not in EARTHS:
        raise ValueError(f"unknown earth {earth!r}; choose one of {EARTHS}")
    return earth


def flat_planet_gravity(altitude: float) -> float:
    """Gravity [m/s^2] of the nearly flat planet at ``altitude`` [m] above its surface."""
    return FLAT_GM / (FLAT_RADIUS + altitude) ** 2


# --- a tiny writer for JSBSim's function language -------------------------------------------

def num(x) -> str:
    return repr(float(x))


def value(x) -> str:
    return f"<value>{num(x)}</value>"


def prop(name: str) -> str:
    return f"<property>{name}</property>"


def op(name: str, *args: str) -> str:
    return f"<{name}>" + "".join(args) + f"</{name}>"


def product(*args: str) -> str:
    return op("product", *args)


def total(*args: str) -> str:
    return op("sum", *args)


def table(independent: str, data: np.ndarray) -> str:
    """1-D table, linear, clamped at the end points (JSBSim's lookup)."""
    rows = "\n".join(f"{num(x)} {num(y)}" for x, y in zip(data[0], data[1]))
    return (f"<table><independentVar lookup=\"row\">{independent}</independentVar>"
            f"<tableData>\n{rows}\n</tableData></table>")


ALPHA = prop("aero/alpha-rad")
BETA = prop("aero/beta-rad")
ELEVATOR = prop(SURFACE_POSITIONS[1])
AILERON = prop(SURFACE_POSITIONS[0])
P_HAT = product(prop("velocities/p-aero-rad_sec"), prop("aero/bi2vel"))
Q_HAT = product(prop("velocities/q-aero-rad_sec"), prop("aero/ci2vel"))
R_HAT = product(prop("velocities/r-aero-rad_sec"), prop("aero/bi2vel"))


def linear(*terms) -> str:
    """sum of coefficient * expression."""
    return total(*(product(value(c), e) for c, e in terms))


def gryte_blend(p: X8Params) -> str:
    """Gryte's stall blend sigma(alpha), exponents clipped to +-60 as in `x8jax.sim.aero`."""
    def clipped_exp(inner: str) -> str:
        return op("exp", op("max", value(-60.0), op("min", value(60.0), inner)))
    e_minus = clipped_exp(product(value(-p.stall_m), total(ALPHA, value(-p.stall_alpha0))))
    e_plus = clipped_exp(product(value(p.stall_m), total(ALPHA, value(p.stall_alpha0))))
    return op("quotient", total(value(1.0), e_minus, e_plus),
              product(total(value(1.0), e_minus), total(value(1.0), e_plus)))


def static_coefficients(p: X8Params):
    """The alpha-only parts of C_L, C_D, C_m as JSBSim expressions (see `x8jax.sim.aero`)."""
    if p.aero_model == "table":
        cm = total(value(p.cm_0), product(value(p.cm_alpha), ALPHA))
        return table("aero/alpha-rad", np.asarray(p.cl_table)), \
            table("aero/alpha-rad", np.asarray(p.cd_table)), cm
    sigma = prop("aero/x8/stall-blend")
    attached = prop("aero/x8/attached-cl")
    one_minus = total(value(1.0), product(value(-1.0), sigma))
    sin_a, cos_a = op("sin", ALPHA), op("cos", ALPHA)
    signed_sin2 = product(sin_a, op("abs", sin_a))  # sign(a) sin^2(a) for |a| < pi
    aspect_ratio = float(p.span) ** 2 / float(p.wing_area)
    cl = total(product(one_minus, attached),
               product(sigma, value(2.0), signed_sin2, cos_a))
    cd = total(value(p.cd_p),
               product(one_minus, attached, attached,
                       value(1.0 / (math.pi * float(p.oswald) * aspect_ratio))),
               product(sigma, value(2.0), signed_sin2, op("abs", sin_a)))
    cm = total(product(one_minus, total(value(p.cm_0), product(value(p.cm_alpha), ALPHA))),
               product(sigma, value(p.cm_flat_plate), signed_sin2))
    return cl, cd, cm


def aerodynamics(p: X8Params) -> str:
    cl_static, cd_static, cm_static = static_coefficients(p)
    qbar_s = prop("aero/qbar-area")
    span, chord = prop("metrics/bw-ft"), prop("metrics/cbarw-ft")
    cl = total(cl_static, linear((p.cl_q, Q_HAT), (p.cl_de, ELEVATOR)))
    cd = total(cd_static, linear((p.cd_beta, prop("aero/mag-beta-rad")),
                                 (p.cd_beta2, product(BETA, BETA)),
                                 (p.cd_de, op("abs", ELEVATOR))))
    cy = linear((p.cy_beta, BETA), (p.cy_p, P_HAT), (p.cy_r, R_HAT), (p.cy_da, AILERON))
    croll = linear((p.croll_beta, BETA), (p.croll_p, P_HAT), (p.croll_r, R_HAT),
                   (p.croll_da, AILERON))
    cm = total(cm_static, linear((p.cm_q, Q_HAT), (p.cm_de, ELEVATOR)))
    cn = linear((p.cn_beta, BETA), (p.cn_p, P_HAT), (p.cn_r, R_HAT), (p.cn_da, AILERON))
    variables = ""
    if p.aero_model == "gryte":
        variables = (f"<function name=\"aero/x8/stall-blend\">{gryte_blend(p)}</function>\n"
                     f"<function name=\"aero/x8/attached-cl\">"
                     f"{total(value(p.cl_0), product(value(p.cl_alpha), ALPHA))}</function>\n")
    axes = [("DRAG", cd, ()), ("SIDE", cy, ()), ("LIFT", cl, ()),
            ("ROLL", croll, (span,)), ("PITCH", cm, (chord,)), ("YAW", cn, (span,))]
    body = "".join(
        f"<axis name=\"{axis}\"><function name=\"aero/x8/{axis.lower()}\">"
        f"{product(qbar_s, *length, coefficient)}</function></axis>\n"
        for axis, coefficient, length in axes)
    return f"<aerodynamics>\n{variables}{body}</aerodynamics>"


def clip(limit: float) -> str:
    return f"<clipto><min>{num(-limit)}</min><max>{num(limit)}</max></clipto>"


def surface_channel(p: X8Params, name: str, command: str, position: str) -> str:
    """gain -> Tustin second-order filter -> rate limit (if any) -> clip."""
    wn, zeta = float(p.surface_wn), float(p.surface_zeta)
    coefficients = (0.0, 0.0, wn * wn, 1.0, 2.0 * zeta * wn, wn * wn)
    cs = "".join(f"<c{i + 1}>{num(c)}</c{i + 1}>" for i, c in enumerate(coefficients))
    gain = (f"<pure_gain name=\"fcs/x8/{name}-cmd-rad\"><input>{command}</input>"
            f"<gain>{num(p.surface_gain)}</gain></pure_gain>\n")
    rate_limited = math.isfinite(float(p.surface_rate_limit))
    if not rate_limited:
        return gain + (f"<second_order_filter name=\"fcs/x8/{name}-filter\">"
                       f"<input>fcs/x8/{name}-cmd-rad</input>{cs}{clip(p.surface_limit)}"
                       f"<output>{position}</output></second_order_filter>\n")
    return gain + (f"<second_order_filter name=\"fcs/x8/{name}-filter\">"
                   f"<input>fcs/x8/{name}-cmd-rad</input>{cs}</second_order_filter>\n"
                   f"<actuator name=\"fcs/x8/{name}-actuator\"><input>fcs/x8/{name}-filter</input>"
                   f"<rate_limit>{num(p.surface_rate_limit)}</rate_limit>{clip(p.surface_limit)}"
                   f"<output>{position}</output></actuator>\n")


def flight_control(p: X8Params) -> str:
    declared = "".join(f"<property value=\"0\">{name}</property>\n"
                       for name in (*COMMANDS, *SURFACE_POSITIONS, THROTTLE_POSITION))
    channel = (surface_channel(p, "aileron", COMMANDS[0], SURFACE_POSITIONS[0])
               + surface_channel(p, "elevator", COMMANDS[1], SURFACE_POSITIONS[1])
               + f"<lag_filter name=\"fcs/x8/throttle-lag\"><input>{COMMANDS[2]}</input>"
               f"<c1>{num(p.throttle_bandwidth)}</c1><output>{THROTTLE_POSITION}</output>"
               f"</lag_filter>\n")
    return (f"<flight_control name=\"x8\">\n{declared}<channel name=\"x8\">\n{channel}"
            f"</channel>\n</flight_control>")


def origin(name: str) -> str:
    return f"<location name=\"{name}\" unit=\"IN\"><x>0</x><y>0</y><z>0</z></location>"


def planet() -> str:
    """The nearly flat planet, in JSBSim's native units."""
    return (f"<planet name=\"nearly-flat\">"
            f"<semimajor_axis unit=\"FT\">{num(FLAT_RADIUS / FT)}</semimajor_axis>"
            f"<semiminor_axis unit=\"FT\">{num(FLAT_RADIUS / FT)}</semiminor_axis>"
            f"<rotation_rate unit=\"RAD/SEC\">0.0</rotation_rate>"
            f"<GM unit=\"FT3/SEC2\">{num(FLAT_GM / FT**3)}</GM><J2>0.0</J2></planet>")


def aircraft_xml(p: X8Params, earth: str = "flat") -> str:
    """The JSBSim aircraft file of ``p`` over the chosen Earth."""
    check_earth(earth)
    thrust_lbf = float(p.thrust_per_throttle) / LBF
    mass_lbs = float(p.mass) / SLUG * JSBSIM_SLUG_TO_LB
    # negated_crossproduct_inertia="true" makes JSBSim's J13 equal to <ixz>.
    inertia = "".join(f"<{k} unit=\"SLUG*FT2\">{num(v / SLUG_FT2)}</{k}>" for k, v in
                      (("ixx", p.ixx), ("iyy", p.iyy), ("izz", p.izz), ("ixz", p.j13),
                       ("ixy", 0.0), ("iyz", 0.0)))
    return f"""<?xml version="1.0"?>
<!-- Generated by validation.jsbsim_model from x8jax.X8Params: do not edit. -->
<fdm_config name="{AIRCRAFT}" version="2.0" release="BETA">
<fileheader><author>x8jax validation</author>
<description>{escape(describe(p))}</description></fileheader>
<metrics>
<wingarea unit="FT2">{num(p.wing_area / FT**2)}</wingarea>
<wingspan unit="FT">{num(p.span / FT)}</wingspan>
<chord unit="FT">{num(p.chord / FT)}</chord>
{origin("AERORP")}
{origin("EYEPOINT")}
{origin("VRP")}
</metrics>
<mass_balance negated_crossproduct_inertia="true">
{inertia}
<emptywt unit="LBS">{num(mass_lbs)}</emptywt>
{origin("CG")}
</mass_balance>
<ground_reactions/>
<external_reactions>
<force name="thrust" frame="BODY">
<function>{product(prop(THROTTLE_POSITION), value(thrust_lbf))}</function>
{origin("thrust")}
<direction><x>1</x><y>0</y><z>0</z></direction>
</force>
</external_reactions>
{flight_control(p)}
{aerodynamics(p)}
{planet() if earth == "flat" else ""}
</fdm_config>
"""


def describe(p: X8Params) -> str:
    rate = ("no rate limit" if not math.isfinite(float(p.surface_rate_limit))
            else f"surface rate limit {float(p.surface_rate_limit):.4f} rad/s")
    return f"Skywalker X8, aero model {p.aero_model}, J13 {float(p.j13):+.4f} kg m2, {rate}"


def write_aircraft(p: X8Params, root: str | Path, earth: str = "flat") -> Path:
    """Write ``root/aircraft/x8/x8.xml``; returns ``root`` (the FGFDMExec root directory)."""
    root = Path(root)
    directory = root / "aircraft" / AIRCRAFT
    directory.mkdir(parents=True, exist_ok=True)
    (directory / f"{AIRCRAFT}.xml").write_text(aircraft_xml(p, earth))
    return root
