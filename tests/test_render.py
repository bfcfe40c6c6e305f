"""Rendering a recorded flight: frames, videos, the Gymnasium render modes and RecordVideo."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import x8jax  # noqa: E402
import x8jax.gymnasium_env  # noqa: E402,F401  (registers the ids)
from x8jax import render  # noqa: E402
from x8jax.flight import record_flight  # noqa: E402

STEPS = 40


@pytest.fixture(scope="module")
def flight():
    """The PID flying 40 steps in a moderate steady wind towards (30, -10) deg."""
    gains = jax.tree.map(lambda x: jnp.asarray(x)[None], x8jax.PIDGains())
    params = x8jax.make_params("wind", "moderate")
    return record_flight(x8jax.PID, gains, params, np.deg2rad([30.0, -10.0]),
                         jax.random.PRNGKey(0), STEPS)


def test_the_record_holds_the_flight_and_its_wind(flight):
    assert flight.trajectory.attitude.shape == (STEPS, 2) and flight.euler.shape == (STEPS, 3)
    np.testing.assert_array_equal(flight.euler[:, :2], flight.trajectory.attitude)
    assert np.all(np.linalg.norm(flight.wind_ned, axis=1) > 0.1)  # the wind blows
    assert np.all(np.diff(flight.position_ned[:, 0]) > 0)  # flying north
    assert render.flown_steps(flight) == STEPS


def test_frames_show_the_attitude_and_change_with_it(flight):
    renderer = render.FlightRenderer(STEPS * 0.01)
    early, late = renderer.frame(flight, 0), renderer.frame(flight, STEPS - 1)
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
    assert count == 10  # 0.4 s of flight at 25 frames/s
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
    env = gymnasium.make("x8jax/Attitude-nominal-v0", render_mode="rgb_array", max_steps=8)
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
    with pytest.raises(ValueError, match="render_mode 'ansi' is not supported; choose one of"):
        x8jax.gymnasium_env.AttitudeGymEnv(render_mode="ansi")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ValueError, match="needs a display"):
        x8jax.gymnasium_env.AttitudeGymEnv(render_mode="human")


def test_flightgear_stream_carries_the_attitude(flight):
    """Decoded with the structure's published offsets (version 24, big-endian): version at 0,
    latitude at 16, altitude at 24, phi, theta and psi as floats at 36, 40 and 44."""
    import socket
    import struct
    import threading

    from x8jax import flightgear

    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.settimeout(5.0)
    received = []

    def listen():
        while len(received) < STEPS // 2:
            received.append(listener.recv(1024))

    thread = threading.Thread(target=listen)
    thread.start()
    port = listener.getsockname()[1]
    sent = flightgear.stream(flight, f"127.0.0.1:{port}", surface_limit=0.5235, rate_hz=50.0,
                             speed=20.0)
    thread.join()
    listener.close()
    assert sent == STEPS // 2 == len(received)  # every second step at 50 Hz of 100 Hz steps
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
