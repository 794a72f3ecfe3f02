"""``bus.blueprint`` logs a layout as rerun's own blueprint API logs it: the same entities, components and arrow
arrays (container and view ids aside, which are fresh uuids either way), and a viewer's recording holds it."""

from __future__ import annotations

import uuid
from pathlib import Path
from typing import Any

import pytest
import rerun.blueprint as rrb
import rerun_bindings

from agents.viewer import layout
from bus import blueprint
from bus.blueprint import Container, Layout, View
from bus.recording import APPLICATION, Recording

VIEWS: dict[str, Any] = {"3D": rrb.Spatial3DView, "2D": rrb.Spatial2DView, "Graph": rrb.GraphView,
                         "TimeSeries": rrb.TimeSeriesView, "TextLog": rrb.TextLogView}


def _rerun_s(node: View | Container) -> Any:
    """The same layout in rerun's blueprint API."""
    if isinstance(node, View):
        return VIEWS[node.kind](origin=node.origin, name=node.name, contents=list(node.contents))
    children = [_rerun_s(c) for c in node.children]
    if node.kind == "horizontal":
        return rrb.Horizontal(*children, column_shares=list(node.shares) if node.shares else None)
    return rrb.Vertical(*children, row_shares=list(node.shares) if node.shares else None)


def _normalised(logged: list[tuple[str, dict]]) -> list[tuple[str, dict[str, Any]]]:
    """Entity paths and contents with each uuid replaced by its order of first appearance."""
    ids: dict[str, str] = {}

    def name(text: str) -> str:
        for part in text.split("/"):
            if len(part) == 36 and part.count("-") == 4:
                text = text.replace(part, ids.setdefault(part, f"#{len(ids)}"))
        return text

    out = []
    for path, components in logged:
        row: dict[str, Any] = {}
        for d, array in components.items():
            values = array.to_pylist()
            if d.component == "ViewportBlueprint:root_container":
                values = [name(str(uuid.UUID(bytes=bytes(v)))) for v in values]
            elif d.component == "ContainerBlueprint:contents":
                values = [name(v) for v in values]
            row[d.component] = (d.archetype, d.component_type, str(array.type), values)
        out.append((name(path), row))
    return out


CASES = {
    "a run of two robots and a person": layout(["pr2", "baxter"], ("alice",)),
    "one robot": layout(["panda"]),
    "nested, no shares": Layout(Container("vertical", (Container("horizontal", (View("3D", "w", "world"),)),
                                                       View("TextLog", "l", "logs", ("+ logs/**",)))), timeline="wall"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_layout_logs_as_rerun_s_blueprint_does(case: str, monkeypatch: pytest.MonkeyPatch) -> None:
    from rerun.blueprint.api import create_in_memory_blueprint

    ours = CASES[case]
    logged: list[tuple[str, dict]] = []
    real = rerun_bindings.log_arrow_msg

    def spy(path: str, components: dict, static_: bool, recording: Any = None) -> None:
        logged.append((path, components))
        real(path, components=components, static_=static_, recording=recording)

    import rerun._log

    monkeypatch.setattr(rerun._log.bindings, "log_arrow_msg", spy)
    theirs = rrb.Blueprint(_rerun_s(ours.root), rrb.TimePanel(state="expanded", timeline=ours.timeline),
                           collapse_panels=True)
    create_in_memory_blueprint(application_id=APPLICATION, blueprint=theirs)
    assert _normalised(blueprint.entries(ours)) == _normalised(logged)


def test_a_sent_layout_is_in_the_recording(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    rec = Recording("blueprint-test", [str(tmp_path / "r.rrd")], "test")
    rec.text("logs/events", "started", sim_s=0.0)
    rec.blueprint(layout(["pr2"]))
    rec.close()
    stores = RrdReader(tmp_path / "r.rrd").blueprints()
    assert [(s.kind, s.application_id) for s in stores] == [("blueprint", APPLICATION)]
