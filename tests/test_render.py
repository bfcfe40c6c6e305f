"""Rendering a recorded flight: frames, videos, the Gymnasium render modes and RecordVideo."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import x8jax  # noqa: E402
import x8jax.interop.gymnasium_env  # noqa: E402,F401  (registers the ids)
from x8jax.visual import render  # noqa: E402
from x8jax.visual.flight import record_flight  # noqa: E402

STEPS = 40
WIND_ID = "x8jax/Attitude-turbulence-severe-v0"  # the id tests/test_interfaces.py checks


@pytest.fixture(scope="module")
def flight():
    """The PID flying 40 steps of severe turbulence, recorded by the rendering Gymnasium env."""
    env = gymnasium.make(WIND_ID, render_mode="rgb_array", max_steps=STEPS).unwrapped
    act = jax.jit(x8jax.PID.act)
    obs, _ = env.reset(seed=0)
    for _ in range(STEPS):
        obs, *_ = env.step(np.asarray(act(x8jax.PIDGains(), (), obs, None)[0]))
    return env.flight_record()


def test_the_record_holds_the_flight_and_its_wind(flight):
    assert flight.trajectory.attitude.shape == (STEPS + 1, 2)  # the reset, then each step
    assert flight.euler.shape == (STEPS + 1, 3)
    np.testing.assert_allclose(flight.euler[:, :2], flight.trajectory.attitude, atol=1e-6)
    assert np.all(np.linalg.norm(flight.wind_ned[1:], axis=1) > 0.1)  # blowing from the 1st step
    assert np.all(np.diff(flight.position_ned[:, 0]) > 0)  # flying north
    assert render.flown_steps(flight) == STEPS + 1


@pytest.mark.slow  # the rollout's own program: fly's, tested in full below
def test_record_flight_records_what_the_protocol_flies():
    from x8jax.task.evaluate import make_first_seed_rollout
    gains = jax.tree.map(lambda x: jnp.asarray(x)[None], x8jax.PIDGains())
    params, target = x8jax.make_params("wind", "moderate"), np.deg2rad([30.0, -10.0])
    record = record_flight(x8jax.PID, gains, params, target, jax.random.PRNGKey(0), STEPS)
    protocol = make_first_seed_rollout(x8jax.PID, STEPS)(
        gains, params, jnp.asarray(target[None], jnp.float32), jax.random.PRNGKey(0))
    np.testing.assert_array_equal(record.trajectory.attitude, protocol.attitude[0])
    assert np.all(np.linalg.norm(record.wind_ned, axis=1) > 0.1)


def test_frames_show_the_attitude_and_change_with_it(flight):
    renderer = render.FlightRenderer(STEPS * 0.01, first_step=0)
    early, late = renderer.frame(flight, 1), renderer.frame(flight, STEPS)
    assert early.shape == (368, 720, 3) and early.dtype == np.uint8
    assert (early != late).any(axis=2).mean() > 0.01  # the traces grew, the horizon moved
    sky, ground = np.array([0x5B, 0x9B, 0xD5]), np.array([0xA0, 0x70, 0x3C])
    for colour in (sky, ground):  # the attitude indicator is drawn
        assert (np.abs(early.astype(int) - colour).sum(axis=2) < 8).mean() > 0.02


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_videos_are_written_at_the_asked_rate(flight, tmp_path, suffix):
    if suffix == ".mp4":
        pytest.importorskip("imageio_ffmpeg")
    path = tmp_path / f"flight{suffix}"
    count = render.write_video(render.frames(flight, fps=25.0), path, fps=25.0)
    assert count == 11  # 41 records at 25 frames/s: every 4th, and the last
    assert path.stat().st_size > 1000
    if suffix == ".gif":
        from PIL import Image
        with Image.open(path) as gif:
            assert gif.n_frames == count and gif.size == (720, 368)


def test_bad_video_suffix_is_named(tmp_path):
    with pytest.raises(ValueError, match=r"unknown format '\.avi'; choose one of \.gif, \.mp4"):
        render.check_video_path(tmp_path / "out.avi")


def test_record_video_writes_an_episode_of_a_gymnasium_env(tmp_path):
    pytest.importorskip("moviepy")
    env = gymnasium.make(WIND_ID, render_mode="rgb_array", max_steps=8)
    env = gymnasium.wrappers.RecordVideo(env, str(tmp_path), episode_trigger=lambda e: True,
                                         fps=25)
    obs, _ = env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (368, 720, 3) and frame.dtype == np.uint8
    truncated = False
    while not truncated:
        obs, _, _, truncated, _ = env.step(np.array([0.2, -0.1]))
    env.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000


def test_render_modes_are_checked(monkeypatch):
    with pytest.raises(ValueError, match="render_mode 'ansi' is not supported; choose one of "
                                         "'rgb_array', 'human'"):
        x8jax.interop.gymnasium_env.AttitudeGymEnv(render_mode="ansi")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ValueError, match="needs a display"):
        x8jax.interop.gymnasium_env.AttitudeGymEnv(render_mode="human")


def test_flightgear_stream_carries_the_attitude(flight):
    """Decoded with the structure's published offsets (version 24, big-endian): version at 0,
    latitude at 16, altitude at 24, phi, theta and psi as floats at 36, 40 and 44."""
    import socket
    import struct
    import threading

    from x8jax.visual import flightgear

    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.settimeout(5.0)
    received = []

    def listen():
        while len(received) < (STEPS + 1) // 2:
            received.append(listener.recv(1024))

    thread = threading.Thread(target=listen)
    thread.start()
    port = listener.getsockname()[1]
    sent = flightgear.stream(flight, f"127.0.0.1:{port}", surface_limit=0.5235, rate_hz=50.0,
                             speed=20.0)
    thread.join()
    listener.close()
    assert sent == len(received) == (STEPS + 1) // 2  # every second record: 50 Hz of 100 Hz
    for k, packet in enumerate(received):
        step = 2 * k + 1
        assert len(packet) == 408 and struct.unpack_from(">I", packet, 0)[0] == 24
        latitude, altitude = struct.unpack_from(">d", packet, 16)[0], struct.unpack_from(
            ">d", packet, 24)[0]
        phi, theta, psi = struct.unpack_from(">3f", packet, 36)
        np.testing.assert_allclose([phi, theta], flight.trajectory.attitude[step], atol=1e-6)
        assert abs(psi - np.mod(flight.euler[step, 2], 2 * np.pi)) < 1e-5
        assert altitude == pytest.approx(-flight.position_ned[step, 2], abs=1e-3)
        assert latitude > np.deg2rad(flightgear.DEFAULT_START[0])  # north of the start
    with pytest.raises(ValueError, match="expected HOST:PORT"):
        flightgear.parse_address("localhost")


def test_fly_refuses_a_bad_video_or_address_before_flying(tmp_path, capsys):
    from experiments.__main__ import main
    for option, message in ((["--video", "out.avi"], "unknown format '.avi'"),
                            (["--flightgear", "nowhere"], "expected HOST:PORT")):
        assert main(["fly", "--policy", str(tmp_path), "--out", str(tmp_path / "o"),
                     *option]) == 2
        assert message in capsys.readouterr().err


PT = __import__("pathlib").Path(__file__).resolve().parents[2] / \
    "shared/paper-models/ppo/base/seed_1.pt"


@pytest.mark.skipif(not PT.is_file(), reason=f"no checkpoint at {PT}")
@pytest.mark.slow  # the paper's agent flown for 2000 steps, 500 frames rendered twice
def test_fly_writes_playable_animations_of_a_saved_policy(tmp_path):
    from PIL import Image

    from experiments.__main__ import main
    for suffix in (".gif", ".mp4"):
        video = tmp_path / f"flight{suffix}"
        assert main(["fly", "--policy", str(PT), "--target", "30", "-10", "--scenario",
                     "turbulence", "--level", "moderate", "--out", str(tmp_path / suffix[1:]),
                     "--video", str(video)]) == 0
        if suffix == ".gif":
            with Image.open(video) as gif:
                assert gif.n_frames == 500 and gif.info["duration"] == 40  # 20 s at 25 fps
        else:
            import imageio.v2 as imageio
            with imageio.get_reader(video) as reader:
                assert sum(1 for _ in reader) == 500
