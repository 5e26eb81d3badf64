import os

import numpy as np
import pytest

import helfrich
from helfrich import MeshError

# ASCII/binary float formats: VTU/VTK/PLY keep float64 exactly; OBJ/OFF print ~16 digits; STL is float32
TOL = {".vtu": 0.0, ".vtk": 0.0, ".ply": 0.0, ".obj": 1e-12, ".off": 1e-12, ".stl": 1e-6}


@pytest.fixture
def mesh():
    return helfrich.irregular_ellipsoid(resolution=2, seed=5)


@pytest.mark.parametrize("ext", sorted(TOL))
def test_round_trip(tmp_path, mesh, ext):
    path = helfrich.write(tmp_path / f"m{ext}", mesh)
    back = helfrich.read(path)
    if ext == ".stl":  # triangle soup: same surface, numbering rebuilt by merging corners
        assert back.n_vertices == mesh.n_vertices and back.n_faces == mesh.n_faces
        np.testing.assert_allclose(back.vertices[back.faces], mesh.vertices[mesh.faces], atol=TOL[ext])
    else:
        np.testing.assert_array_equal(back.faces, mesh.faces)
        np.testing.assert_allclose(back.vertices, mesh.vertices, rtol=0, atol=TOL[ext])
    assert back.source == path.resolve()


@pytest.mark.parametrize("ext", [".vtu", ".vtk", ".ply"])
def test_point_data_round_trip(tmp_path, mesh, ext):
    H = helfrich.mean_curvature(mesh)
    helfrich.write(tmp_path / f"m{ext}", mesh, point_data={"H": H})
    back = helfrich.read(tmp_path / f"m{ext}")
    np.testing.assert_allclose(np.ravel(back.point_data["H"]), H, rtol=1e-15)


def test_vtu_cell_data(tmp_path, mesh):
    import meshio

    helfrich.write(tmp_path / "m.vtu", mesh, cell_data={"area": np.arange(mesh.n_faces, dtype=float)})
    raw = meshio.read(tmp_path / "m.vtu")
    np.testing.assert_array_equal(raw.cell_data["area"][0], np.arange(mesh.n_faces))


def test_point_data_dropped_with_warning_for_obj(tmp_path, mesh):
    with pytest.warns(UserWarning, match="OBJ cannot store the data arrays"):
        helfrich.write(tmp_path / "m.obj", mesh, point_data={"H": np.zeros(mesh.n_vertices)})


def test_stl_soup_is_merged(tmp_path):
    import meshio

    ico = helfrich.icosphere(1)
    soup = ico.vertices[ico.faces].reshape(-1, 3)
    faces = np.arange(soup.shape[0]).reshape(-1, 3)
    meshio.write(tmp_path / "soup.stl", meshio.Mesh(soup, [("triangle", faces)]), binary=True)
    m = helfrich.read(tmp_path / "soup.stl")
    assert m.n_vertices == ico.n_vertices and m.topology.euler_characteristic == 2


def test_unknown_format(tmp_path, mesh):
    with pytest.raises(MeshError, match=r"unknown mesh format '.xyz'; use one of .obj, .off, .ply, .stl, .vtk, .vtu"):
        helfrich.write(tmp_path / "m.xyz", mesh)
    (tmp_path / "m.xyz").write_text("1 2 3\n")
    with pytest.raises(MeshError, match="cannot read .* unknown mesh format '.xyz'"):
        helfrich.read(tmp_path / "m.xyz")


def test_missing_and_corrupt_files(tmp_path):
    with pytest.raises(MeshError, match="no such file"):
        helfrich.read(tmp_path / "nope.vtu")
    (tmp_path / "bad.vtu").write_text("this is not xml")
    with pytest.raises(MeshError, match=r"cannot read .*bad.vtu' as VTU"):
        helfrich.read(tmp_path / "bad.vtu")


def test_open_mesh_file_gives_mesh_error(tmp_path):
    import meshio

    ico = helfrich.icosphere(1)
    meshio.write(tmp_path / "open.ply", meshio.Mesh(ico.vertices, [("triangle", ico.faces[1:])]))
    with pytest.raises(MeshError, match="mesh is open"):
        helfrich.read(tmp_path / "open.ply")


def test_quads_rejected(tmp_path):
    import meshio

    pts = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    meshio.write(tmp_path / "q.vtu", meshio.Mesh(pts, [("quad", np.array([[0, 1, 2, 3]]))]))
    with pytest.raises(MeshError, match=r"non-triangle surface cells \(quad\); triangulate"):
        helfrich.read(tmp_path / "q.vtu")


def test_never_overwrites_input(tmp_path, mesh):
    p = helfrich.write(tmp_path / "in.vtu", mesh)
    before = p.read_bytes()
    m = helfrich.read(p)
    moved = m.with_vertices(m.vertices * 1.1)
    with pytest.raises(MeshError, match="refusing to overwrite the input mesh"):
        helfrich.write(p, moved)
    assert p.read_bytes() == before


def test_atomic_write_leaves_no_temporary_and_keeps_old_file_on_failure(tmp_path, mesh, monkeypatch):
    import meshio

    target = helfrich.write(tmp_path / "out.vtu", mesh)
    before = target.read_bytes()

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(meshio, "write", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        helfrich.write(target, mesh.with_vertices(mesh.vertices * 2))
    assert target.read_bytes() == before
    assert os.listdir(tmp_path) == ["out.vtu"]


def test_wrong_point_data_length(tmp_path, mesh):
    with pytest.raises(MeshError, match=r"point_data\['H'\] has 3 rows, mesh has"):
        helfrich.write(tmp_path / "m.vtu", mesh, point_data={"H": np.zeros(3)})


def test_outputs_get_the_usual_permissions(tmp_path, mesh):
    mask = os.umask(0o022)
    try:
        p = helfrich.write(tmp_path / "m.vtu", mesh)
    finally:
        os.umask(mask)
    assert (p.stat().st_mode & 0o777) == 0o644
