"""The viser GUI: run control, cut-frame toggle and a gain editor per node.

A typed gain goes to the node as a GainsUpdate; the field then shows the node's active
value from its acknowledgement (a rejected value snaps back and the message is shown).
Vector gains are edited as comma-separated numbers. When writes need a token (the
server binds beyond loopback) the GUI is read-only: viser has no authentication, so
writes then go through the token-checked REST API only.
"""

from __future__ import annotations

import logging
import threading

import viser

from dashboard.api import GAIN_NODES, TRAJECTORIES
from dashboard.scene import RobotScene
from dashboard.state import Hub

log = logging.getLogger("dashboard")


def _fmt(v) -> str:
    return ", ".join(f"{x:g}" for x in v)


class DashboardGui:
    """GUI handles bound to a `Hub`.

    Args:
        server: the viser server. hub: the zenoh side. scene: for the cut-frame toggle.
        read_only: disable every write control.
    """

    def __init__(self, server: viser.ViserServer, hub: Hub, scene: RobotScene, read_only: bool) -> None:
        self.server, self.hub, self.read_only = server, hub, read_only
        gui = server.gui
        gui.configure_theme(control_layout="collapsible", control_width="medium", show_logo=False)
        self.message = gui.add_markdown("read-only: writes need the token (REST API)" if read_only else "")
        with gui.add_folder("Run control"):
            for label, cmd in (("Start", "resume"), ("Pause", "pause"), ("Resume", "resume"), ("Stop", "stop")):
                self._button(label, cmd)
            self.reference = gui.add_dropdown("Reference", TRAJECTORIES, initial_value="joint", disabled=read_only)
            b = gui.add_button("Restart with reference", disabled=read_only)
            b.on_click(lambda _: self.hub.run("restart", self.reference.value))
            self._button("Reset to initial state", "restart")
            self._button("E-STOP", "estop", color="red")
            self._button("Release e-stop", "reset")
        cuts = gui.add_checkbox("Show cut frames", True)
        cuts.on_update(lambda _: scene.show_cuts(cuts.value))
        self.fields: dict[str, dict[str, object]] = {}
        self._folders: dict[str, object] = {}
        self._lock = threading.Lock()

    def _button(self, label: str, command: str, color: str | None = None) -> None:
        b = self.server.gui.add_button(label, color=color, disabled=self.read_only)
        b.on_click(lambda _: self.hub.run(command))

    def build_missing(self) -> None:
        """Add the gain folder of every node that answers and has none yet (nodes start late)."""
        for node in GAIN_NODES:
            if node in self.fields:
                continue
            gains = self.hub.get_gains(node, timeout=0.3)
            if gains:
                self._build(node, gains)

    def _build(self, node: str, gains: dict) -> None:
        gui = self.server.gui
        fields: dict[str, object] = {}
        with gui.add_folder(f"Gains: {node}", expand_by_default=False):
            for name, v in sorted(gains.items()):
                if isinstance(v, list):
                    h = gui.add_text(name, _fmt(v), disabled=self.read_only)
                else:
                    h = gui.add_number(name, float(v), step=1e-6, disabled=self.read_only)
                h.on_update(self._on_edit(node, name))
                fields[name] = h
        self.fields[node] = fields

    def _on_edit(self, node: str, name: str):
        def cb(event: viser.GuiEvent) -> None:
            if event.client is None:  # our own write of the active value
                return
            h = self.fields[node][name]
            try:
                value = [float(x) for x in h.value.split(",")] if isinstance(h.value, str) else float(h.value)
            except ValueError:
                self.message.content = f"**{node}.{name}**: not a number or list of numbers"
                return
            ack = self.hub.put_gains(node, {name: value}, origin="gui")
            if ack is None:
                self.message.content = f"**{node}.{name}**: no acknowledgement"
            else:
                self.message.content = f"**{node}.{name}**: " + ("applied" if ack.ok else f"rejected: {ack.error}")
                self.show_active(node, ack.gains)

        return cb

    def show_active(self, node: str, gains: dict) -> None:
        """Write the node's active values into its fields."""
        for name, h in self.fields.get(node, {}).items():
            if name in gains:
                v = gains[name]
                h.value = _fmt(v) if isinstance(v, list) else float(v)
