"""Physical parameters: inertial properties from shape, validation, TOML round trip."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from traydesign import params as P


def _grid_inertia(points: np.ndarray, mass: float):
    """Inertia about the origin, first moment, of equal point masses (a quadrature)."""
    m = mass / len(points)
    r2 = np.sum(points**2, axis=1)
    inertia = m * (np.sum(r2) * np.eye(3) - points.T @ points)
    return inertia, m * points.sum(axis=0)


def _box_cloud(size, center, n=40):
    axes = [(np.arange(n) + 0.5) / n * s - s / 2 for s in size]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    return g + np.asarray(center)


def _cylinder_cloud(radius, height, center, n=60, k=64, nz=8):
    """Midpoint rule in (r, theta, z); returns points and weights (area element r dr dtheta)."""
    r = (np.arange(n) + 0.5) / n * radius
    th = 2 * np.pi * (np.arange(k) + 0.5) / k
    z = (np.arange(nz) + 0.5) / nz * height - height / 2
    R, TH, Z = np.meshgrid(r, th, z, indexing="ij")
    pts = np.stack([R * np.cos(TH), R * np.sin(TH), Z], -1).reshape(-1, 3)
    w = R.ravel()
    return pts + np.asarray(center), w / w.sum()


def test_box_inertia_about_pivot_matches_quadrature():
    size, center, m = (0.1, 0.2, 0.3), (0.05, -0.02, -0.3), 0.7
    body = P.box(m, size, center)
    inertia, h = _grid_inertia(_box_cloud(size, center), m)
    np.testing.assert_allclose(body.inertia_pivot, inertia, rtol=2e-3, atol=1e-7)
    np.testing.assert_allclose(body.h, h, atol=1e-12)


@pytest.mark.parametrize("radius,height", [(0.2, 0.001), (0.04, 0.08)])
def test_cylinder_and_disk_inertia_about_pivot_matches_quadrature(radius, height):
    center, m = (0.01, 0.0, -0.25), 0.5
    body = P.cylinder(m, radius, height, center)
    pts, w = _cylinder_cloud(radius, height, center)
    r2 = np.sum(pts**2, axis=1)
    inertia = m * (np.sum(w * r2) * np.eye(3) - (pts * w[:, None]).T @ pts)
    np.testing.assert_allclose(body.inertia_pivot, inertia, rtol=5e-3, atol=1e-7)


def test_spatial_mass_matrix_symmetric_psd_and_additive():
    s = P.preset("paper").with_(offset_x=0.03, offset_y=-0.02)
    for body in (s.tray_body, s.object_body, s.combined_body, *s.point_mass_bodies()):
        M = body.spatial_mass_matrix
        np.testing.assert_allclose(M, M.T, atol=1e-15)
        assert np.min(np.linalg.eigvalsh(M)) > -1e-12
    np.testing.assert_allclose(s.combined_body.spatial_mass_matrix,
                               s.tray_body.spatial_mass_matrix + s.object_body.spatial_mass_matrix, atol=1e-14)


def test_spatial_mass_matrix_gives_momentum_of_point_cloud():
    """M [omega; v] = [angular momentum about pivot; linear momentum] of the rigid body."""
    size, center, m = (0.1, 0.1, 0.2), (0.02, 0.0, -0.2), 0.4
    body = P.box(m, size, center)
    pts = _box_cloud(size, center, n=30)
    rng = np.random.default_rng(1)
    w, v = rng.normal(size=3), rng.normal(size=3)
    vel = v + np.cross(w, pts)
    mi = m / len(pts)
    L = mi * np.sum(np.cross(pts, vel), axis=0)
    p = mi * vel.sum(axis=0)
    np.testing.assert_allclose(body.spatial_mass_matrix @ np.r_[w, v], np.r_[L, p], rtol=2e-3, atol=1e-6)


def test_paper_preset_geometry():
    s = P.preset("paper")
    assert s.n_contacts == 4 and s.n_ropes == 4 and s.mu == 0.1
    np.testing.assert_allclose(s.contact_points_body[:, 2], -0.3)
    np.testing.assert_allclose(np.linalg.norm(s.anchor_points_body[:, :2], axis=1), 0.2)
    np.testing.assert_allclose(s.combined_body.c, [0, 0, (0.5 * (-0.3005) + 0.5 * (-0.25))])
    d = s.derived()
    assert d["combined_mass_kg"] == 1.0
    assert 1.0 < d["period_s"] < 1.2


def test_offset_moves_contacts():
    s = P.preset("paper").with_(offset_x=0.05)
    np.testing.assert_allclose(s.contact_points_body[:, 0].mean(), 0.05)


def test_hardware_presets_friction_table():
    assert P.preset("cup", "static").mu == 0.34 and P.preset("cup", "hanging").mu == 0.26
    assert P.preset("bottle", "static").mu == 0.22 and P.preset("bottle").mu == 0.19
    assert P.preset("bottle").obj.height == 0.19 and P.preset("cup").obj.mass == 0.239
    assert "assumed" in P.preset("cup").note


BAD_CASES = [
    (dict(tray_mass=0.0), "tray.mass"),
    (dict(tray_mass=-1.0), "tray.mass"),
    (dict(mass=0.0), "object.mass"),
    (dict(length=-0.3), "length"),
    (dict(length=0.0), "length"),
    (dict(height=0.0), "object.height"),
    (dict(size_x=-0.1), "object.size_x"),
    (dict(tray_thickness=0.0), "tray.thickness"),
    (dict(tray_radius=0.0), "tray.radius"),
    (dict(mu=-0.1), "mu"),
    (dict(mu=float("nan")), "mu"),
    (dict(length=float("inf")), "length"),
    (dict(mass=float("nan")), "object.mass"),
    (dict(offset_x=0.16), "object.offset"),
    (dict(offset_x=0.1, offset_y=0.1), "object.offset"),
    (dict(offset_y=float("inf")), "object.offset_y"),
    (dict(n_ropes=2), "n_ropes"),
    (dict(shape="cylinder", n_contacts=2), "object.n_contacts"),
    (dict(shape="sphere"), "object.shape"),
    (dict(mass="heavy"), "object.mass"),
]


@pytest.mark.parametrize("change,field", BAD_CASES)
def test_validation_names_the_field(change, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        P.preset("paper").with_(**change)


def test_unknown_preset_and_keys():
    with pytest.raises(ValueError, match="preset"):
        P.preset("teapot")
    with pytest.raises(ValueError, match="object.colour"):
        P.loads_toml('[object]\ncolour = "red"\n')
    with pytest.raises(ValueError, match="speed"):
        P.loads_toml("speed = 3\n")
    with pytest.raises(ValueError, match="malformed"):
        P.loads_toml("length = = 3\n")
    with pytest.raises(ValueError, match="no such file"):
        P.load("/nonexistent/config.toml")


@settings(max_examples=40, deadline=None)
@given(
    length=st.floats(0.05, 2.0), mu=st.floats(0.0, 1.5), mass=st.floats(0.01, 5.0), height=st.floats(0.01, 0.5),
    off=st.floats(-0.05, 0.05), shape=st.sampled_from(["box", "cylinder"]), n=st.integers(3, 12),
)
def test_toml_round_trip_is_lossless(tmp_path_factory, length, mu, mass, height, off, shape, n):
    s = P.preset("paper").with_(length=length, mu=mu, mass=mass, height=height, offset_x=off, shape=shape,
                                n_contacts=n, radius=0.04, note='quote " and \\ back')
    assert P.loads_toml(P.dumps_toml(s)) == s
    path = tmp_path_factory.mktemp("cfg") / "sys.toml"
    P.save(s, path)
    assert P.load(path) == s


def test_combined_body_addition_keeps_mass_and_com():
    s = P.preset("bottle").with_(offset_x=0.02)
    comb = s.combined_body
    assert math.isclose(comb.mass, s.tray.mass + s.obj.mass)
    np.testing.assert_allclose(comb.h, s.tray_body.h + s.object_body.h)
