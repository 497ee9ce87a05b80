"""Camera paths: JSON parsing with line-numbered errors, spline sampling, look-at, no flips,
constant speed, and the bundled demo paths."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from addon.core import camera_path as cp
from addon.core.rotation import quaternions_to_matrices
from addon.formats.camera_path_file import write_path

ROOT = Path(__file__).resolve().parents[2]


def doc(**extra):
    d = {"scanreel_camera_path": 1, "fps": 24, "keyframes": [
        {"frame": 1, "location": [0, 0, 1], "look_at": [5, 0, 1]},
        {"frame": 25, "location": [4, 4, 1], "look_at": [5, 5, 0], "lens": 50},
        {"frame": 49, "location": [0, 8, 2], "look_at": [0, 0, 0]},
    ]}
    d.update(extra)
    return d


def view_dirs(rotations):
    return -quaternions_to_matrices(rotations)[:, :, 2]


def write(tmp_path, text):
    p = tmp_path / "p.json"
    p.write_text(text)
    return p


# --------------------------------------------------------------------------- parsing

@pytest.mark.smoke
def test_round_trip_through_json(tmp_path):
    path = cp.parse_path(doc(name="t", constant_speed=True, fstop=2.8))
    out = tmp_path / "rt.json"
    write_path(path, out)
    again = cp.read_path(out)
    a, b = cp.sample_path(path), cp.sample_path(again)
    np.testing.assert_allclose(a.locations, b.locations, atol=1e-5)
    np.testing.assert_allclose(a.rotations, b.rotations, atol=1e-6)
    assert again.name == "t" and again.constant_speed and again.fstop == 2.8
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rt.json"]   # no partial file


def test_invalid_json_names_the_line(tmp_path):
    lines = json.dumps(doc(), indent=2).splitlines()
    broken = next(i for i, s in enumerate(lines) if '"frame": 25' in s)
    lines[broken] = lines[broken].rstrip(",")          # drop the comma after a field
    p = write(tmp_path, "\n".join(lines))
    with pytest.raises(cp.CameraPathError, match=r"p\.json, line \d+: invalid JSON") as err:
        cp.read_path(p)
    # json reports the line where the comma was expected (the next field's line).
    assert err.value.line in (broken + 1, broken + 2)


def test_missing_field_names_keyframe_and_line(tmp_path):
    d = doc()
    del d["keyframes"][1]["location"]
    text = json.dumps(d, indent=2)
    line_of_key1 = next(i + 1 for i, s in enumerate(text.splitlines()) if '"frame": 25' in s)
    with pytest.raises(cp.CameraPathError, match=r"keyframes\[1\]: missing field 'location'") as err:
        cp.read_path(write(tmp_path, text))
    # The keyframe object opens one line above its first field.
    assert err.value.line in (line_of_key1 - 1, line_of_key1)
    assert str(err.value).startswith(str(tmp_path / "p.json") + ", line ")


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.pop("scanreel_camera_path"), "schema version"),
    (lambda d: d.update(scanreel_camera_path=7), "unsupported schema version 7"),
    (lambda d: d.update(fps=-1), r"field 'fps' must be > 0"),
    (lambda d: d.update(interpolation="SMOOTH"), "must be one of CATMULL_ROM"),
    (lambda d: d.update(colour="red"), "unknown field 'colour'"),
    (lambda d: d["keyframes"][2].update(frame=25), r"keyframes\[2\]\.frame 25 must be greater"),
    (lambda d: d["keyframes"][0].update(location=[0, 0]), r"keyframes\[0\]\.location must be a list of 3"),
    (lambda d: d["keyframes"][0].update(rotation=[1, 0, 0, 0]), "exactly one of 'look_at' and 'rotation'"),
    (lambda d: d["keyframes"][1].update(lens=0), r"keyframes\[1\]\.lens must be > 0"),
    (lambda d: d["keyframes"][0].update(look_at=[0, 0, 1]), "coincides with its location"),
    (lambda d: d.update(keyframes=d["keyframes"][:1]), "at least 2 keyframes"),
    (lambda d: d.update(frame_start=40, frame_end=10), "empty frame range"),
])
def test_bad_fields_raise_clear_errors(tmp_path, mutate, message):
    d = doc()
    mutate(d)
    with pytest.raises(cp.CameraPathError, match=message):
        cp.read_path(write(tmp_path, json.dumps(d, indent=2)))


def test_missing_file():
    with pytest.raises(cp.CameraPathError, match="file not found"):
        cp.read_path("/nonexistent/path.json")


def test_camera_path_error_is_a_value_error():
    assert issubclass(cp.CameraPathError, ValueError)


# --------------------------------------------------------------------------- sampling

@pytest.mark.smoke
def test_passes_through_keys_and_looks_at_targets():
    path = cp.parse_path(doc())
    s = cp.sample_path(path)
    assert s.frames.tolist() == list(range(1, 50))
    for key in path.keyframes:
        i = int(key.frame) - 1
        np.testing.assert_allclose(s.locations[i], key.location, atol=1e-9)
        want = (key.look_at - key.location) / np.linalg.norm(key.look_at - key.location)
        np.testing.assert_allclose(view_dirs(s.rotations[i:i + 1])[0], want, atol=1e-9)
    assert s.lens[24] == pytest.approx(50) and s.lens[0] == pytest.approx(35)
    # Focus defaults to the look-at distance; no f-stop means no depth of field.
    assert s.focus_distance[0] == pytest.approx(5.0)
    assert not s.use_dof and np.isnan(s.fstop).all()


def test_rotations_are_unit_and_upright():
    s = cp.sample_path(cp.parse_path(doc()))
    np.testing.assert_allclose(np.linalg.norm(s.rotations, axis=1), 1.0, atol=1e-12)
    m = quaternions_to_matrices(s.rotations)
    np.testing.assert_allclose(np.einsum("kij,kil->kjl", m, m), np.broadcast_to(np.eye(3), m.shape), atol=1e-9)
    # Camera x axis stays horizontal (no roll) for look-at keys with up = +Z.
    assert np.abs(m[:, 2, 0]).max() < 1e-9


def test_no_flips_on_a_full_turn():
    # Orbit twice around a target: the yaw passes 180 degrees four times.
    angles = np.linspace(0, 4 * math.pi, 17)
    keys = [{"frame": 1 + 6 * i, "location": [5 * math.cos(a), 5 * math.sin(a), 2], "look_at": [0, 0, 1]}
            for i, a in enumerate(angles)]
    s = cp.sample_path(cp.parse_path({"scanreel_camera_path": 1, "keyframes": keys}))
    dots = np.einsum("ij,ij->i", s.rotations[1:], s.rotations[:-1])
    assert dots.min() > 0.99                       # no sign flips, small steps
    d = view_dirs(s.rotations)
    target = np.array([0, 0, 1.0]) - s.locations
    target /= np.linalg.norm(target, axis=1, keepdims=True)
    assert np.einsum("ij,ij->i", d, target).min() > 0.999


def test_rotation_keys_take_the_short_way():
    q0 = np.array([1.0, 0, 0, 0])
    half = math.radians(170) / 2
    q1 = -np.array([math.cos(half), 0, 0, math.sin(half)])      # 170 deg about z, given with a negated sign
    d = {"scanreel_camera_path": 1, "keyframes": [
        {"frame": 1, "location": [0, 0, 0], "rotation": q0.tolist()},
        {"frame": 11, "location": [1, 0, 0], "rotation": q1.tolist()}]}
    s = cp.sample_path(cp.parse_path(d))
    assert np.einsum("ij,ij->i", s.rotations[1:], s.rotations[:-1]).min() > 0.98
    # Mid-way is 85 degrees about z, not the long way (-95).
    w, z = s.rotations[5, 0], s.rotations[5, 3]
    assert math.degrees(2 * math.atan2(z * np.sign(w), abs(w))) == pytest.approx(85, abs=3)


def test_look_straight_down_keeps_roll():
    # Tilt down to look exactly along -up, then back up on the same side.
    d = {"scanreel_camera_path": 1, "interpolation": "LINEAR", "keyframes": [
        {"frame": 1, "location": [-1, 0, 5], "look_at": [0, 0, 0]},
        {"frame": 11, "location": [0, 0, 5], "look_at": [0, 0, 0]},   # exactly along -up
        {"frame": 21, "location": [-1, 0.3, 5], "look_at": [0, 0, 0]}]}
    s = cp.sample_path(cp.parse_path(d))
    assert np.isfinite(s.rotations).all()
    assert np.einsum("ij,ij->i", s.rotations[1:], s.rotations[:-1]).min() > 0.9


def test_constant_speed_equalises_steps():
    d = doc()
    d["keyframes"][1]["frame"] = 5             # a very uneven timing
    plain = cp.sample_path(cp.parse_path(d))
    steps = np.linalg.norm(np.diff(plain.locations, axis=0), axis=1)
    assert steps.max() / steps.min() > 3
    d["constant_speed"] = True
    even = cp.sample_path(cp.parse_path(d))
    steps = np.linalg.norm(np.diff(even.locations, axis=0), axis=1)
    assert steps.max() / steps.min() < 1.05
    np.testing.assert_allclose(even.locations[[0, -1]], plain.locations[[0, -1]], atol=1e-9)


def test_centripetal_spline_has_no_overshoot_loop():
    # Keys close together then far apart: uniform Catmull-Rom loops, centripetal stays monotone in x.
    pts = np.array([[0, 0, 0], [1, 0.1, 0], [1.05, 0.0, 0], [10, 0, 0]], float)
    seg = np.repeat(np.arange(3), 50)
    u = np.tile(np.linspace(0, 1, 50), 3)
    x = cp.catmull_rom(pts, seg, u, alpha=0.5)[:, 0]
    assert np.all(np.diff(x) > -1e-9)
    x_uniform = cp.catmull_rom(pts, seg, u, alpha=0.0)[:, 0]
    assert np.any(np.diff(x_uniform) < -1e-3)


def test_linear_and_constant_segments():
    d = doc(interpolation="LINEAR")
    d["keyframes"][1]["interpolation"] = "CONSTANT"
    s = cp.sample_path(cp.parse_path(d))
    np.testing.assert_allclose(s.locations[12], [2, 2, 1])              # linear half-way
    np.testing.assert_allclose(s.locations[30], [4, 4, 1])              # held
    assert s.lens[12] == pytest.approx(42.5)


def test_depth_of_field_from_keys():
    d = doc()
    d["keyframes"][1]["fstop"] = 2.0
    d["keyframes"][2]["focus_distance"] = 3.0
    s = cp.sample_path(cp.parse_path(d))
    assert s.use_dof and np.all(s.fstop == 2.0)
    assert s.focus_distance[-1] == pytest.approx(3.0)
    assert s.focus_distance[0] == pytest.approx(5.0)    # look-at distance of key 0


def test_frames_outside_keys_hold():
    s = cp.sample_path(cp.parse_path(doc(frame_start=-5, frame_end=60)))
    np.testing.assert_allclose(s.locations[0], [0, 0, 1])
    np.testing.assert_allclose(s.locations[-1], [0, 8, 2])


def test_path_from_samples_round_trip():
    s = cp.sample_path(cp.parse_path(doc()))
    path = cp.path_from_samples(s.frames, s.locations, s.rotations, s.lens, fps=24)
    again = cp.sample_path(path)
    np.testing.assert_allclose(again.locations, s.locations, atol=1e-9)
    assert np.abs(np.abs(np.einsum("ij,ij->i", again.rotations, s.rotations)) - 1).max() < 1e-9


# --------------------------------------------------------------------------- demo paths

@pytest.mark.smoke
@pytest.mark.parametrize("name", ["aisle_walk", "stalls_crane", "balcony_sweep"])
def test_demo_paths_fit_in_the_theatre(name):
    from addon.core import theatre

    path = cp.read_path(ROOT / "camera_paths" / f"{name}.json")
    s = cp.sample_path(path)
    assert len(s.frames) >= 48
    x, y, z = s.locations.T
    # The theatre's free air (addon/core/theatre.py docstring): the aisle low down, or above
    # the seats in the middle of the hall.
    in_aisle = (np.abs(x) < theatre.AISLE_HALF_WIDTH) & (z < 3.6) & (y > 9) & (y < 24)
    above_seats = (np.abs(x) < 5.5) & (y > 9) & (y < 18.5) & (z > 1.2) & (z < 8.8)
    assert np.all(in_aisle | above_seats), name
    assert np.einsum("ij,ij->i", s.rotations[1:], s.rotations[:-1]).min() > 0.98


def test_demo_paths_keep_clear_of_the_theatre():
    demo = pytest.importorskip("addon.core.demo")
    locations = np.concatenate([cp.sample_path(cp.read_path(p)).locations
                                for p in sorted((ROOT / "camera_paths").glob("*.json"))])
    # Half a metre from any surface: well beyond the near clip, no wall fills the frame.
    assert demo.clearance(locations).min() > 0.5
