"""Peer adapters: every peer's H converted to our sign convention, and the peers' accuracy in the study."""

import numpy as np
import pytest

import helfrich
from helfrich import peers, studies

from conftest import need  # the peers are the bench extra


def test_peers_in_the_accuracy_study(tmp_path):
    need("igl")
    need("rtree")
    rows = studies.convergence_study("sphere", irregular=False, methods=peers.PEERS, sizes=(2562,))
    for r in rows:  # both peers see the sphere (H converted to ours): measured 5.4 % and 10 % here
        assert abs(r["rel_error"]) < 0.15
    with pytest.raises(ValueError, match="unknown peer"):
        peers.peer_bending_energy(helfrich.icosphere(1), "meshlab")


def test_peer_mean_curvature_signs_and_unknown_peer():
    """Every peer returns H > 0 near 1 on the unit sphere in our convention (the cotangent
    peer's sign comes from the vertex normals, so an inward result would show)."""
    need("igl")
    m = helfrich.icosphere(3)
    for peer in peers.PEERS + ("libigl_cotan",):
        H = peers.peer_mean_curvature(m, peer)
        assert H.shape == (m.n_vertices,) and abs(np.median(H) - 1) < 0.15, peer
    with pytest.raises(ValueError, match="unknown peer"):
        peers.peer_mean_curvature(m, "meshlab")
