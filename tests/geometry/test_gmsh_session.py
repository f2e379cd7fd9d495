"""The one gmsh session: a model of its own, a caller's gmsh state kept as it was."""

from __future__ import annotations

import pytest

gmsh = pytest.importorskip("gmsh")

from cimodel.geometry.gmsh_session import gmsh_session  # noqa: E402


def test_owned_session_is_finalised_and_options_reset():
    assert not gmsh.isInitialized()
    with gmsh_session("a") as (g, set_option):
        assert g.isInitialized() and g.model.getCurrent() == "a"
        assert g.option.getNumber("General.Terminal") == 0
        assert g.option.getNumber("General.NumThreads") == 1
        set_option("Mesh.Algorithm", 6)
    assert not gmsh.isInitialized()


def test_borrowed_session_keeps_the_callers_model_and_options():
    gmsh.initialize(argv=[], readConfigFiles=False, interruptible=False)
    try:
        gmsh.model.add("caller")
        gmsh.model.geo.addPoint(0, 0, 0)
        gmsh.model.geo.synchronize()
        gmsh.option.setNumber("Mesh.Algorithm", 5)
        gmsh.option.setString("Geometry.OCCTargetUnit", "M")
        with gmsh_session("inner") as (g, set_option):
            assert g.model.getCurrent() == "inner" and g.model.getEntities(0) == []
            set_option("Mesh.Algorithm", 6)
            set_option("Geometry.OCCTargetUnit", "MM")
            with gmsh_session("nested") as (g2, set2):  # re-entrant
                set2("Mesh.Algorithm", 1)
                assert g2.model.getCurrent() == "nested"
            assert g.model.getCurrent() == "inner" and g.option.getNumber("Mesh.Algorithm") == 6
        assert gmsh.isInitialized()
        assert gmsh.model.getCurrent() == "caller" and len(gmsh.model.getEntities(0)) == 1
        assert "inner" not in gmsh.model.list() and "nested" not in gmsh.model.list()
        assert gmsh.option.getNumber("Mesh.Algorithm") == 5
        assert gmsh.option.getString("Geometry.OCCTargetUnit") == "M"
    finally:
        gmsh.finalize()


def test_an_error_in_the_session_is_not_masked_and_gmsh_is_left_clean():
    with pytest.raises(RuntimeError, match="inside the session"):
        with gmsh_session("boom"):
            raise RuntimeError("inside the session")
    assert not gmsh.isInitialized()
