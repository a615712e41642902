"""An FMU's content stamp covers the whole builder: a change to any module of cosim/fmus (the
FMU sources, the bundle, the binaries, the model description, the stamp, the build) changes the
stamp, so every FMU built before it is stale and rebuilt before a run."""

from __future__ import annotations

from cosim.fmus import stamp
from cosim.fmus.sources import FMU_SOURCES
from tests.test_import_graph import import_graph, reachable


def test_the_stamp_covers_every_module_the_build_runs():
    graph = import_graph()
    builder = {m for m in reachable(graph, "cosim.fmus.build") | {"cosim.fmus.build"} if m.startswith("cosim.fmus.")}
    assert {"cosim.fmus.sources", "cosim.fmus.bundle", "cosim.fmus.binaries", "cosim.fmus.model_description",
            "cosim.fmus.stamp"} <= builder
    stamped = {f"cosim.fmus.{p.stem}" for p in stamp.builder_files()}
    assert not builder - stamped, f"modules of the build the stamp does not cover: {sorted(builder - stamped)}"
    labels = [label for label, _ in stamp.stamp_inputs(FMU_SOURCES["Trajectory"], shim=True)]
    assert [f"builder {p.name}" for p in stamp.builder_files()] == [l for l in labels if l.startswith("builder ")]


def test_an_edit_of_any_module_of_the_builder_changes_the_stamp(tmp_path, monkeypatch):
    source = FMU_SOURCES["Trajectory"]
    real = stamp.content_stamp(source, shim=True)
    copies = []
    for path in stamp.builder_files():
        copy = tmp_path / path.name
        copy.write_bytes(path.read_bytes())
        copies.append(copy)
    monkeypatch.setattr(stamp, "builder_files", lambda: list(copies))
    assert stamp.content_stamp(source, shim=True) == real          # the same bytes: the same stamp
    seen = {real}
    for copy in copies:
        data = copy.read_bytes()
        copy.write_bytes(data + b"\n# an edit\n")
        edited = stamp.content_stamp(source, shim=True)
        copy.write_bytes(data)
        assert edited not in seen, f"an edit of cosim/fmus/{copy.name} left the stamp as it was"
        seen.add(edited)
    assert stamp.content_stamp(source, shim=True) == real
