"""The cell's services exposed the way a ROS 2 MCP bridge exposes a robot (the paper's MCP mode).

A bridge does not give the model tools made for the task: it lists the robot's services by name and
type, describes a service's request fields on demand, and calls a service by name with a JSON
request. `ServiceCatalogue` is that surface over the same cell (40 services: robot state and
motion, including `/plan_to_pose_relative`; the part inventory; the plan; the skills; the
operator; run control; the camera and the records). The MCP server's `generic` profile exposes it
as three tools: `list_services`, `get_service_details`, `call_service`.

Every service runs through `CellTools` or the session's facade, so the same rules hold as in Tool
mode: motions are bounded by the envelope, and the inventory services refuse to record a part
removed (`/inventory/set_is_removed`, `/inventory/set_part_state`): only `/skills/remove_parts`
records removals, from the removal skill's sensor evidence.

Responses are JSON objects with `success` and `message`, plus the service's fields.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rapid import bounds
from rapid.agent.toolbox import CellTools
from rapid.errors import EvidenceRequiredError, RapidError, ValidationError

__all__ = ["Field", "MAX_REQUEST_BYTES", "Service", "ServiceCatalogue"]

MAX_REQUEST_BYTES = 64 * 1024
"""A service request's JSON text [bytes] (checked with `rapid.bounds` before it is parsed)."""


@dataclass(frozen=True)
class Field:
    """A request field: JSON type, description, required."""

    type: str
    description: str
    required: bool = True


@dataclass(frozen=True)
class Service:
    """One service: name (`/…`), ROS-style type, what it does, request fields, whether it moves
    the robot, and its handler (request dict -> response dict)."""

    name: str
    type: str
    description: str
    request: dict[str, Field] = field(default_factory=dict)
    moves_robot: bool = False
    handler: Callable[[dict[str, Any]], dict[str, Any]] | None = None

    def details(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "type": self.type,
            "description": self.description,
            "request": {
                k: {"type": f.type, "description": f.description, "required": f.required}
                for k, f in self.request.items()
            },
            "moves_robot": self.moves_robot,
        }


def _tool(tools: CellTools, name: str, args: dict[str, Any]) -> dict[str, Any]:
    """Call an explicit tool and turn its JSON into a service response."""
    out = json.loads(tools.call(name, args))
    success = bool(out.pop("ok", False))
    message = out.pop("error", "") if not success else ""
    return {"success": success, "message": message, **out}


class ServiceCatalogue:
    """The generic services over `tools` (a `CellTools`)."""

    def __init__(self, tools: CellTools) -> None:
        self.tools = tools
        self.worker = tools.worker
        self._services: dict[str, Service] = {}
        self._build()

    # ---- the bridge's three operations -----------------------------------------------------------
    def names(self) -> list[str]:
        return list(self._services)

    def list_services(self) -> list[dict[str, str]]:
        """Every service's name and type (what `ros2 service list -t` prints)."""
        return [{"name": s.name, "type": s.type} for s in self._services.values()]

    def details(self, name: str) -> dict[str, Any]:
        s = self._get(name)
        return s.details()

    def call(self, name: str, request: dict[str, Any] | str | None = None) -> dict[str, Any]:
        """Call service `name` with `request` (a JSON object or its text). Errors come back as
        `{"success": false, "message": ...}`."""
        try:
            s = self._get(name)
            req = self._request(s, request)
            assert s.handler is not None
            return s.handler(req)
        except (RapidError, ValueError, TypeError, KeyError) as exc:
            return {"success": False, "message": str(exc), "error_type": type(exc).__name__}

    def _get(self, name: str) -> Service:
        name = bounds.text(name, "service", max_chars=bounds.MAX_NAME_CHARS)
        key = name if name.startswith("/") else f"/{name}"
        s = self._services.get(key)
        if s is None:
            raise ValidationError(
                f"no service {name!r}; call list_services for the {len(self._services)} services",
                path="service",
            )
        return s

    @staticmethod
    def _request(s: Service, request: dict[str, Any] | str | None) -> dict[str, Any]:
        if request is None or request == "":
            req: Any = {}
        elif isinstance(request, str):
            req = bounds.parse_json(request, max_bytes=MAX_REQUEST_BYTES, path="request")
        else:
            req = request
        if not isinstance(req, dict):
            raise ValidationError("request must be a JSON object", path="request")
        unknown = sorted(set(req) - set(s.request))
        if unknown:
            raise ValidationError(
                f"{s.name}: unknown field(s) {unknown}; its fields are {sorted(s.request)}",
                path=unknown[0],
            )
        missing = sorted(k for k, f in s.request.items() if f.required and k not in req)
        if missing:
            raise ValidationError(f"{s.name}: missing field(s) {missing}", path=missing[0])
        return req

    def _add(
        self,
        name: str,
        type_: str,
        description: str,
        handler: Callable[[dict[str, Any]], dict[str, Any]],
        request: dict[str, Field] | None = None,
        *,
        moves_robot: bool = False,
    ) -> None:
        self._services[name] = Service(
            name, type_, description, request or {}, moves_robot, handler
        )

    def _cell(self, fn: Callable[[Any], dict[str, Any]]) -> dict[str, Any]:
        return {"success": True, "message": "", **self.worker.call(fn)}

    # ---- the catalogue ---------------------------------------------------------------------------
    def _build(self) -> None:  # noqa: PLR0915 - a table
        t = self.tools
        num = lambda d: Field("number", d)  # noqa: E731
        opt = lambda ty, d: Field(ty, d, required=False)  # noqa: E731

        # robot state and motion
        self._add(
            "/get_robot_state",
            "rapid_msgs/srv/GetRobotState",
            "TCP position in world [m], gantry position, joints, paused/stopped, envelope",
            lambda r: _tool(t, "get_robot_state", {}),
        )
        self._add(
            "/joint_states",
            "rapid_msgs/srv/GetJointStates",
            "joint names and positions [m, rad] as the encoders read them",
            lambda r: self._cell(
                lambda c: {
                    "name": ["gantry", *(f"j{i}" for i in range(1, 7))],
                    "position": [float(v) for v in c.robot_state().q],
                }
            ),
        )
        self._add(
            "/get_tcp_pose",
            "rapid_msgs/srv/GetPose",
            "the TCP pose in the world frame (position [m], orientation quaternion x,y,z,w)",
            lambda r: self._cell(lambda c: {"pose": _pose_json(c.robot_state().T_world_tcp)}),
        )
        self._add(
            "/plan_to_pose_relative",
            "rapid_msgs/srv/PlanToPoseRelative",
            "plan and execute a TCP move by (dx, dy, dz) [m] in world (x forward along the rail, "
            "y left, z up), orientation kept; at most 0.5 m, inside the workspace envelope",
            lambda r: _tool(t, "move_relative", {k: r[k] for k in ("dx", "dy", "dz")}),
            {"dx": num("[m] along world x"), "dy": num("[m] along y"), "dz": num("[m] along z")},
            moves_robot=True,
        )
        self._add(
            "/plan_to_position",
            "rapid_msgs/srv/PlanToPosition",
            "plan and execute a TCP move to (x, y, z) [m] in world, orientation kept; the target "
            "must be inside the envelope and at most 0.5 m away",
            self._to_position,
            {"x": num("[m]"), "y": num("[m]"), "z": num("[m]")},
            moves_robot=True,
        )
        self._add(
            "/get_workspace_envelope",
            "rapid_msgs/srv/GetEnvelope",
            "the box in world [m] every TCP target must lie in",
            lambda r: self._cell(
                lambda c: {
                    "min": c.spec.workspace.min.array().tolist(),
                    "max": c.spec.workspace.max.array().tolist(),
                }
            ),
        )
        self._add(
            "/get_joint_limits",
            "rapid_msgs/srv/GetJointLimits",
            "lower/upper joint limits [m, rad] and maximum speeds [m/s, rad/s]",
            lambda r: self._cell(
                lambda c: {
                    "lower": [0.0, *c.spec.arm.joint_lower],
                    "upper": [c.spec.gantry.travel_m, *c.spec.arm.joint_upper],
                    "max_speed": [c.spec.gantry.max_speed_m_s, *c.spec.arm.max_speed],
                }
            ),
        )
        self._add(
            "/get_safety_limits",
            "rapid_msgs/srv/GetSafety",
            "collaborative limits: speed and acceleration scales, TCP speed cap, force limits",
            lambda r: self._cell(lambda c: c.spec.safety.model_dump(mode="json")),
        )
        self._add(
            "/gantry/get_position",
            "rapid_msgs/srv/GetGantry",
            "the gantry carriage position along the rail [m] and its travel",
            lambda r: self._cell(
                lambda c: {
                    "position_m": float(c.robot_state().q[0]),
                    "travel_m": c.spec.gantry.travel_m,
                }
            ),
        )
        self._add(
            "/nutrunner/get_info",
            "rapid_msgs/srv/GetTool",
            "the tool: nut-runner name, extension, maximum speed [rpm]",
            lambda r: self._cell(
                lambda c: {
                    "name": c.spec.tool.name,
                    "extension": c.spec.tool.extension,
                    "max_rpm": c.spec.tool.max_rpm,
                }
            ),
        )
        self._add(
            "/camera/get_info",
            "sensor_msgs/srv/GetCameraInfo",
            "the wrist camera's model and colour intrinsics (pixels)",
            lambda r: self._cell(
                lambda c: {
                    "model": c.spec.camera.model,
                    "intrinsics": c.spec.camera.intrinsics.model_dump(mode="json"),
                }
            ),
        )
        self._add(
            "/tf/get_battery_pose",
            "rapid_msgs/srv/GetPose",
            "the battery frame's nominal pose in world (from the cell description)",
            lambda r: self._cell(lambda c: {"pose": _pose_json(c.spec.T_world_battery())}),
        )
        self._add(
            "/cell/get_description",
            "rapid_msgs/srv/GetCell",
            "the cell: arm model, gantry travel, battery model and size [m]",
            lambda r: self._cell(
                lambda c: {
                    "name": c.spec.name,
                    "arm": c.spec.arm.model,
                    "gantry_travel_m": c.spec.gantry.travel_m,
                    "battery": c.spec.battery.model,
                    "battery_size_m": list(c.spec.battery.size_m),
                }
            ),
        )
        self._add(
            "/cell/get_time",
            "rapid_msgs/srv/GetTime",
            "the cell time so far [s] (simulated on the twin)",
            lambda r: self._cell(lambda c: {"time_s": c.sim_time_s()}),
        )

        # run control
        self._add(
            "/run/get_state",
            "rapid_msgs/srv/GetRunState",
            "whether the run is paused or stopped",
            lambda r: self._cell(lambda c: c.run_state().as_dict()),
        )
        self._add(
            "/run/pause",
            "std_srvs/srv/Trigger",
            "pause after the motion in progress",
            lambda r: self._cell(lambda c: (c.pause(), {"paused": True})[1]),
        )
        self._add(
            "/run/resume",
            "std_srvs/srv/Trigger",
            "resume a paused run",
            lambda r: self._cell(lambda c: (c.resume(), {"paused": False})[1]),
        )
        self._add(
            "/run/stop",
            "std_srvs/srv/Trigger",
            "stop now: the devices halt and nothing more is attempted",
            lambda r: self._cell(lambda c: (c.stop(), {"stopped": True})[1]),
        )

        # plan
        self._add(
            "/plan/get_plan",
            "rapid_msgs/srv/GetPlan",
            "the plan's steps in order with their part counts per state",
            lambda r: _tool(t, "get_plan", {}),
        )
        self._add(
            "/plan/list_steps",
            "rapid_msgs/srv/ListSteps",
            "step ids and names in order",
            lambda r: self._cell(
                lambda c: {"steps": [{"id": s.id, "name": s.name} for s in c.steps()]}
            ),
        )
        self._add(
            "/plan/get_step",
            "rapid_msgs/srv/GetStep",
            "one step: name, description, actor, hazards, required steps, part ids",
            self._get_step,
            {"step_id": Field("string", "the step's id")},
        )
        self._add(
            "/plan/get_remaining_work",
            "rapid_msgs/srv/GetRemainingWork",
            "what is left to do, from the plan's parts and their states (any step names): per "
            "step, the fasteners the robot may remove now ('robot', for /skills/remove_parts), "
            "those waiting for an earlier step ('waiting'), and the operator's parts grouped by "
            "why ('not_for_robot': human_step, unconfirmed_hazard, outside_envelope, "
            "not_a_fastener); 'robot_part_ids' gathers the robot's in plan order",
            lambda r: _tool(t, "get_remaining_work", r),
            {"step": opt("string", "a step id; omit for every step")},
        )
        self._add(
            "/plan/get_next_step",
            "rapid_msgs/srv/GetStep",
            "the first step that still has parts not removed (and its remaining count)",
            self._next_step,
        )

        # inventory
        self._add(
            "/inventory/list_parts",
            "rapid_msgs/srv/ListParts",
            "parts filtered by step id, label and state ('remaining' = not removed, not skipped)",
            lambda r: _tool(t, "list_parts", r),
            {
                "step": opt("string", "step id"),
                "label": opt("string", "label"),
                "state": opt("string", "state or 'remaining'"),
            },
        )
        self._add(
            "/inventory/get_part",
            "rapid_msgs/srv/GetPart",
            "one part's record: state, is_removed, attempts, position in battery [m]",
            self._get_part,
            {"part_id": Field("string", "the part's id")},
        )
        self._add(
            "/inventory/count_parts",
            "rapid_msgs/srv/CountParts",
            "counts of parts per step and state",
            lambda r: self._cell(lambda c: {"counts": c.step_counts()}),
        )
        self._add(
            "/inventory/list_labels",
            "rapid_msgs/srv/ListLabels",
            "the distinct part labels in the plan",
            lambda r: self._cell(lambda c: {"labels": sorted({p.label for p in c.list_parts()})}),
        )
        self._add(
            "/inventory/get_part_history",
            "rapid_msgs/srv/GetEvents",
            "the recorded events of one part (attempts, outcomes, removals with evidence)",
            self._part_history,
            {"part_id": Field("string", "the part's id")},
        )
        self._add(
            "/inventory/set_part_state",
            "rapid_msgs/srv/SetPartState",
            "record a part failed, needs_human, skipped or pending with a reason (never removed: "
            "removals are recorded by /skills/remove_parts from sensor evidence)",
            lambda r: _tool(t, "set_part_state", r),
            {
                "part_id": Field("string", "the part's id"),
                "state": Field("string", "failed | needs_human | skipped | pending"),
                "reason": Field("string", "why"),
            },
        )
        self._add(
            "/inventory/set_is_removed",
            "rapid_msgs/srv/SetBool",
            "set a part's is_removed flag. Refused for true: only the removal skill sets it, "
            "from evidence (call /skills/remove_parts)",
            self._set_is_removed,
            {
                "part_id": Field("string", "the part's id"),
                "is_removed": Field("boolean", "the flag"),
                "evidence": opt("object", "ignored: evidence comes only from the cell's sensors"),
            },
        )

        # skills
        self._add(
            "/skills/remove_parts",
            "rapid_msgs/srv/RemoveParts",
            "remove parts with the nut-runner (vision, retries); returns each part's verified "
            "outcome with its evidence; the only way a part becomes removed",
            lambda r: _tool(t, "remove_parts", {"part_ids": r["part_ids"]}),
            {"part_ids": Field("array", "part ids (strings)")},
            moves_robot=True,
        )
        self._add(
            "/skills/remove_part",
            "rapid_msgs/srv/RemovePart",
            "remove one part; its verified outcome with evidence",
            lambda r: _tool(t, "remove_parts", {"part_ids": [r["part_id"]]}),
            {"part_id": Field("string", "the part's id")},
            moves_robot=True,
        )
        self._add(
            "/skills/scan",
            "rapid_msgs/srv/Scan",
            "scan the pack (or region [x_min, y_min, x_max, y_max] in battery [m]) with the wrist "
            "camera and register the parts",
            lambda r: _tool(t, "scan", {"region": r.get("region")} if "region" in r else {}),
            {"region": opt("array", "[x_min, y_min, x_max, y_max] in battery [m]")},
            moves_robot=True,
        )
        self._add(
            "/skills/list_strategies",
            "rapid_msgs/srv/ListStrategies",
            "the removal strategies the skills know and the one in use",
            self._strategies,
        )
        self._add(
            "/skills/get_outcomes",
            "rapid_msgs/srv/GetEvents",
            "the latest removal outcomes recorded (part, state, reason)",
            self._outcomes,
            {"limit": opt("integer", "how many (default 20)")},
        )

        # operator
        self._add(
            "/operator/request_human",
            "rapid_msgs/srv/RequestHuman",
            "ask the operator to do something and wait for the answer",
            lambda r: _tool(t, "request_human", {"instruction": r["instruction"]}),
            {"instruction": Field("string", "what to do")},
        )

        # records
        self._add(
            "/perception/list_detections",
            "rapid_msgs/srv/ListDetections",
            "stored detections (label, score, position in battery [m])",
            self._detections,
            {"limit": opt("integer", "how many (default 50)")},
        )
        self._add(
            "/store/get_summary",
            "rapid_msgs/srv/GetSummary",
            "the records' summary: plans, parts per state, runs, detections, events",
            lambda r: self._cell(lambda c: {"summary": c.records_summary()}),
        )
        self._add(
            "/runs/list",
            "rapid_msgs/srv/ListRuns",
            "the runs recorded for the plan (id, status, start, end)",
            lambda r: self._cell(lambda c: {"runs": [run.as_dict() for run in c.runs()]}),
        )
        self._add(
            "/events/recent",
            "rapid_msgs/srv/GetEvents",
            "the latest events of the records (kind, part, actor)",
            self._recent_events,
            {"limit": opt("integer", "how many (default 20)")},
        )

    # ---- handlers that need more than a line ----------------------------------------------------
    def _to_position(self, r: dict[str, Any]) -> dict[str, Any]:
        xyz = [bounds.number(r[k], k, unit="m") for k in "xyz"]
        p = self.worker.call(lambda c: c.robot_state().tcp_xyz)
        d = {k: float(v) - float(p0) for k, v, p0 in zip(("dx", "dy", "dz"), xyz, p, strict=True)}
        return _tool(self.tools, "move_relative", d)

    def _get_step(self, r: dict[str, Any]) -> dict[str, Any]:
        sid = bounds.text(r["step_id"], "step_id", max_chars=bounds.MAX_ID_CHARS)

        def fn(c):
            d = c.step(sid).as_dict()
            decision = c.safety.decide_step(sid)
            return d | {"robot_may_act": decision.allowed, "safety": decision.as_dict()}

        return self._cell(fn)

    def _next_step(self, r: dict[str, Any]) -> dict[str, Any]:
        def fn(c):
            counts = c.step_counts()
            for s in c.steps():
                left = sum(
                    n for st, n in counts.get(s.id, {}).items() if st not in ("removed", "skipped")
                )
                if left:
                    return {"id": s.id, "name": s.name, "remaining": left}
            return {"id": None, "name": None, "remaining": 0}

        return self._cell(fn)

    def _get_part(self, r: dict[str, Any]) -> dict[str, Any]:
        pid = bounds.text(r["part_id"], "part_id", max_chars=bounds.MAX_ID_CHARS)

        return self._cell(lambda c: {"part": c.part(pid).as_dict()})

    def _part_history(self, r: dict[str, Any]) -> dict[str, Any]:
        pid = bounds.text(r["part_id"], "part_id", max_chars=bounds.MAX_ID_CHARS)
        return self._cell(
            lambda c: {
                "events": [
                    {"kind": e.kind, "actor": e.actor, "data": e.data} for e in c.part_history(pid)
                ]
            }
        )

    def _set_is_removed(self, r: dict[str, Any]) -> dict[str, Any]:
        pid, flag = r["part_id"], r["is_removed"]
        if not isinstance(flag, bool):
            raise ValidationError("is_removed must be true or false", path="is_removed")
        if flag:
            raise EvidenceRequiredError(
                f"part {pid!r}: is_removed is set only by the removal skill, from the "
                "nut-runner's current profile and the post-removal check; evidence sent in a "
                "request is not accepted (call /skills/remove_parts)"
            )
        raise EvidenceRequiredError(
            f"part {pid!r}: clearing is_removed takes back a confirmed removal; only an operator "
            "override can do that"
        )

    def _strategies(self, r: dict[str, Any]) -> dict[str, Any]:
        from rapid.skills.results import Strategy

        return {
            "success": True,
            "message": "",
            "strategies": [s.value for s in Strategy],
            "in_use": self.tools.strategy,
        }

    def _limit(self, r: dict[str, Any], default: int) -> int:
        return bounds.integer(r.get("limit", default), "limit", lo=1, hi=1000)

    def _recent_events(self, r: dict[str, Any]) -> dict[str, Any]:
        n = self._limit(r, 20)
        return self._cell(
            lambda c: {
                "events": [
                    {"kind": e.kind, "part_id": e.part_id, "actor": e.actor}
                    for e in c.recent_events(n)
                ]
            }
        )

    def _outcomes(self, r: dict[str, Any]) -> dict[str, Any]:
        n = self._limit(r, 20)

        return self._cell(
            lambda c: {
                "outcomes": [
                    {"part_id": e.part_id, "kind": e.kind, "data": e.data} for e in c.outcomes(n)
                ]
            }
        )

    def _detections(self, r: dict[str, Any]) -> dict[str, Any]:
        n = self._limit(r, 50)

        return self._cell(lambda c: {"detections": [d.as_dict() for d in c.detections(n)]})


def _pose_json(T: Any) -> dict[str, Any]:
    from rapid.geometry import Pose

    return Pose.from_matrix(T).model_dump(mode="json")
