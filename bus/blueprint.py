"""The viewer's default layout of a recording as rerun blueprint archetypes, built like ``bus.archetypes`` builds
data and sent through rerun's native layer, so that the launcher, which sends it, does not import the rerun
package for it (0.4 s of CPU; its blueprint API is most of that).

A layout is views (a kind, a name, the entity subtree it shows and a query of what in it) in nested horizontal and
vertical containers; the time panel open on one timeline, the blueprint and selection panels collapsed.
``entries`` is what gets logged, in the order rerun's ``Blueprint`` logs it; ``tests/test_blueprint.py`` checks
it equal to what rerun's own blueprint API logs for the same layout.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pyarrow as pa
from rerun_bindings import ComponentDescriptor

from bus.archetypes import Components

VIEW_KINDS = ("3D", "2D", "Graph", "TimeSeries", "TextLog")  # rerun's view class identifiers
CONTAINER_KINDS = {"horizontal": 2, "vertical": 3}  # rerun.blueprint.components.ContainerKind
PANEL_COLLAPSED, PANEL_EXPANDED = 2, 3  # rerun.blueprint.components.PanelState
TIMELINE = "blueprint"  # the timeline a blueprint is logged on, at sequence 0


@dataclass(frozen=True)
class View:
    """``kind`` one of ``VIEW_KINDS``; ``contents`` rerun query expressions (``$origin`` is ``origin``)."""

    kind: str
    name: str
    origin: str
    contents: tuple[str, ...] = ("$origin/**",)


@dataclass(frozen=True)
class Container:
    """Children side by side (``horizontal``) or stacked (``vertical``), sized by ``shares`` if given."""

    kind: str
    children: tuple[View | Container, ...]
    shares: tuple[float, ...] | None = None


@dataclass(frozen=True)
class Layout:
    root: Container
    timeline: str  # the time panel's


def _descriptor(archetype: str, field: str, component_type: str) -> ComponentDescriptor:
    module = "rerun.components" if component_type == "Name" else "rerun.blueprint.components"
    return ComponentDescriptor(f"{archetype}:{field}", archetype=f"rerun.blueprint.archetypes.{archetype}",
                               component_type=f"{module}.{component_type}")


def _strings(values: tuple[str, ...] | list[str]) -> pa.Array:
    return pa.array(list(values), pa.utf8())


def _panel(archetype: str, state: int) -> Components:
    return {_descriptor(archetype, "state", "PanelState"): pa.array([state], pa.uint8())}


def entries(layout: Layout, new_id: Callable[[], uuid.UUID] = uuid.uuid4) -> list[tuple[str, Components]]:
    """Every (entity path, components) the layout is logged as: each view and container (children first), the
    viewport naming the root container, the panels."""
    out: list[tuple[str, Components]] = []

    def log(node: View | Container) -> str:
        if isinstance(node, View):
            path = f"view/{new_id()}"
            out.append((f"{path}/ViewContents", {
                _descriptor("ViewContents", "query", "QueryExpression"): _strings(node.contents)}))
            out.append((path, {
                _descriptor("ViewBlueprint", "class_identifier", "ViewClass"): _strings([node.kind]),
                _descriptor("ViewBlueprint", "display_name", "Name"): _strings([node.name]),
                _descriptor("ViewBlueprint", "space_origin", "ViewOrigin"): _strings([node.origin])}))
            return path
        children = [log(c) for c in node.children]
        path = f"container/{new_id()}"
        components = {
            _descriptor("ContainerBlueprint", "container_kind", "ContainerKind"): pa.array(
                [CONTAINER_KINDS[node.kind]], pa.uint8()),
            _descriptor("ContainerBlueprint", "contents", "IncludedContent"): _strings(children)}
        if node.shares is not None:
            horizontal = node.kind == "horizontal"
            field, component = ("col_shares", "ColumnShare") if horizontal else ("row_shares", "RowShare")
            components[_descriptor("ContainerBlueprint", field, component)] = pa.array(node.shares, pa.float32())
        out.append((path, components))
        return path

    root = log(layout.root)
    root_id = uuid.UUID(root.split("/", 1)[1]).bytes
    out.append(("viewport", {_descriptor("ViewportBlueprint", "root_container", "RootContainer"): pa.array(
        [list(root_id)], pa.list_(pa.field("item", pa.uint8(), nullable=False), 16))}))
    out.append(("blueprint_panel", _panel("PanelBlueprint", PANEL_COLLAPSED)))
    out.append(("selection_panel", _panel("PanelBlueprint", PANEL_COLLAPSED)))
    out.append(("time_panel", _panel("TimePanelBlueprint", PANEL_EXPANDED) | {
        _descriptor("TimePanelBlueprint", "timeline", "TimelineName"): _strings([layout.timeline])}))
    return out


def send(layout: Layout, application_id: str, recording: Any) -> None:
    """Send ``layout`` as the default blueprint of ``recording``'s application (a native recording stream),
    leaving a layout the person has changed in the viewer as it is."""
    import rerun_bindings as bindings

    stream = bindings.new_blueprint(application_id=application_id, make_default=False, make_thread_default=False,
                                    default_enabled=True)
    bindings.set_time_sequence(TIMELINE, 0, recording=stream)
    for path, components in entries(layout):
        bindings.log_arrow_msg(path, components=components, static_=False, recording=stream)
    storage = bindings.memory_recording(recording=stream)
    if storage is None:
        raise RuntimeError("rerun made no memory sink for the blueprint")
    bindings.send_blueprint(storage, False, True, recording=recording)
