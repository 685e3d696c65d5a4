"""The typed interfaces of app/ui/actions.py hold: the service has every member a tab asks of it
(`InspectorActions`, same parameters), and the tab every action and view its panels use."""

from __future__ import annotations

import inspect
from pathlib import Path

import pytest

from app.server.service import InspectorService
from app.ui.actions import InspectorActions, TabActions, TabView
from app.ui.tab import Tab


def _members(protocol: type) -> dict[str, object]:
    """The protocol's own methods and properties (not typing's machinery)."""
    return {
        name: value
        for name, value in vars(protocol).items()
        if not name.startswith("_") and (callable(value) or isinstance(value, property))
    }


def _params(fn: object) -> list[str]:
    return [p for p in inspect.signature(fn).parameters if p != "self"]


def test_the_service_is_what_a_tab_asks_of_it(dataset: Path) -> None:
    service = InspectorService(dataset)
    assert isinstance(service, InspectorActions)
    members = _members(InspectorActions)
    assert {"submit_corrections", "rebuild_playback", "chunk_series", "start_job"} <= set(members)
    for name, proto in members.items():
        impl = getattr(InspectorService, name, None)
        assert callable(impl), f"InspectorService has no {name}"
        assert _params(impl)[: len(_params(proto))] == _params(proto), name


@pytest.mark.parametrize("protocol", [TabActions, TabView])
def test_the_tab_has_every_action_and_view_its_panels_use(protocol: type) -> None:
    members = _members(protocol)
    assert members
    for name, proto in members.items():
        impl = getattr(Tab, name, None)
        assert impl is not None, f"Tab has no {name}"
        if isinstance(proto, property):
            assert isinstance(impl, property), f"Tab.{name} is not a property"
        else:
            assert _params(impl) == _params(proto), name
    for name in protocol.__annotations__:  # state the panels read, set in Tab.__init__
        assert f"self.{name}" in inspect.getsource(Tab.__init__), f"Tab sets no {name}"
