"""PX4's failsafe state machine without MAVLink: the policy as a table, the arbitration apart from it.

*Policy* (:data:`POLICY`): one :class:`Rule` per condition: what the condition is called, the
parameter that selects its action and how that parameter's PX4 values map onto an
:class:`Action` with its clear condition and whether the operator may take over
(``src/modules/commander/failsafe/failsafe.cpp``: ``fromNavDllOrRclActParam``, ``fromGfActParam``,
``fromBatteryWarningActParam``, ``fromOffboardLossActParam``).

*Machinery* (:class:`Failsafe`, PX4's ``framework.cpp``): each update takes the set of failing
conditions; a newly failing condition adds its action, a cleared one removes it (at once, or only
after a mode change or disarm, or never, as its clear condition says); the most severe action
wins (:class:`Action` is ordered as PX4's ``FailsafeBase::Action``); each condition is announced
once when it fails and once when it is regained, and the selected action once when it changes. An
operator mode change during a failsafe is a *takeover* (the action drops to a warning) unless an
active action forbids it (Terminate, Disarm, an invalid position), as PX4's ``userTakeoverAllowed``.
Nothing here knows the vehicle: the autopilot evaluates the conditions and applies the action.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from mavquad.autopilot.modes import Mode

__all__ = ["ACTION_NAMES", "POLICY", "Action", "Clear", "Decision", "Failsafe", "Rule", "Selection", "Takeover"]


class Action(enum.IntEnum):
    """PX4's FailsafeBase::Action, in its order: a later one takes precedence."""

    NONE = 0
    WARN = 1
    FALLBACK_POSCTL = 2
    FALLBACK_ALTCTL = 3
    FALLBACK_STAB = 4
    HOLD = 5
    RTL = 6
    LAND = 7
    DESCEND = 8
    DISARM = 9
    TERMINATE = 10


ACTION_NAMES = {Action.FALLBACK_POSCTL: "Position", Action.FALLBACK_ALTCTL: "Altitude",
                Action.FALLBACK_STAB: "Manual", Action.HOLD: "Hold", Action.RTL: "Return", Action.LAND: "Land",
                Action.DESCEND: "Descend", Action.DISARM: "Disarm", Action.TERMINATE: "Terminate"}
_TAKEOVER_ACTIONS = (Action.HOLD, Action.RTL, Action.LAND, Action.DESCEND)  # PX4 actionAllowsUserTakeover


class Clear(enum.Enum):
    """When an action goes away once its condition has cleared (PX4 ClearCondition; OnDisarm unused)."""

    WHEN_CLEARS = "when the condition clears"
    ON_MODE_CHANGE_OR_DISARM = "on a mode change or disarm"
    NEVER = "never (reboot)"


class Takeover(enum.IntEnum):
    """May the operator take over by a mode change? PX4's Always/AlwaysModeSwitchOnly/Auto are ALWAYS here."""

    ALWAYS = 0
    NEVER = 1


@dataclass(frozen=True, slots=True)
class Decision:
    action: Action
    clear: Clear = Clear.WHEN_CLEARS
    takeover: Takeover = Takeover.ALWAYS


# ------------------------------------------------------------------ the PX4 parameter mappings
def nav_dll_act(value: int) -> Decision:
    """NAV_DLL_ACT (and NAV_RCL_ACT): 0 disabled, 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm."""
    return {1: Decision(Action.HOLD),
            2: Decision(Action.RTL, Clear.ON_MODE_CHANGE_OR_DISARM),
            3: Decision(Action.LAND, Clear.ON_MODE_CHANGE_OR_DISARM),
            5: Decision(Action.TERMINATE, Clear.NEVER, Takeover.NEVER),
            6: Decision(Action.DISARM, Clear.WHEN_CLEARS, Takeover.NEVER)}.get(value, Decision(Action.NONE))


def nav_rcl_act(value: int) -> Decision:
    """NAV_RCL_ACT as NAV_DLL_ACT; 0 (disabled) and undefined values: a stick mode cannot run without
    sticks, and PX4's mode fallback then ends in Return."""
    decision = nav_dll_act(value)
    return Decision(Action.RTL) if decision.action is Action.NONE else decision


def com_obl_rc_act(value: int) -> Decision:
    """COM_OBL_RC_ACT: 0 Position, 1 Altitude, 2 Manual, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm.
    A mode fallback: the operator may always take over, and it clears when setpoints come back."""
    action = {0: Action.FALLBACK_POSCTL, 1: Action.FALLBACK_ALTCTL, 2: Action.FALLBACK_STAB, 3: Action.RTL,
              4: Action.LAND, 5: Action.HOLD, 6: Action.TERMINATE, 7: Action.DISARM}.get(value,
                                                                                      Action.FALLBACK_POSCTL)
    if action is Action.TERMINATE:
        return Decision(action, Clear.NEVER, Takeover.NEVER)
    return Decision(action)


def gf_action(value: int) -> Decision:
    """GF_ACTION: 0 none, 1 warning, 2 Hold, 3 Return, 4 Terminate, 5 Land (undefined: warning)."""
    return {0: Decision(Action.NONE), 2: Decision(Action.HOLD, Clear.ON_MODE_CHANGE_OR_DISARM),
            3: Decision(Action.RTL, Clear.ON_MODE_CHANGE_OR_DISARM),
            4: Decision(Action.TERMINATE, Clear.NEVER, Takeover.NEVER),
            5: Decision(Action.LAND, Clear.ON_MODE_CHANGE_OR_DISARM)}.get(value, Decision(Action.WARN))


def _low_battery(level: str) -> Callable[[int], Decision]:
    """COM_LOW_BAT_ACT: 0 warning, 1 Return, 2 Land, 3 Return at critical and Land at emergency (PX4's
    LowBatteryAction; 1 is hidden in PX4's parameter list). LOW is always only a warning."""
    def decide(value: int) -> Decision:
        if level == "critical":
            return Decision({1: Action.RTL, 2: Action.LAND, 3: Action.RTL}.get(value, Action.WARN))
        if level == "emergency":
            return Decision({1: Action.RTL, 2: Action.LAND, 3: Action.LAND}.get(value, Action.WARN))
        return Decision(Action.WARN)
    return decide


@dataclass(frozen=True, slots=True)
class Rule:
    """One row of the policy: condition -> action, selected by ``param`` (None: a fixed action)."""

    condition: str
    cause: str  # what the announcement says (the condition's own detail text replaces it when given)
    param: str | None
    decide: Callable[[int], Decision]
    regained: str | None = None  # said when the condition clears


POLICY: tuple[Rule, ...] = (
    Rule("manual_control_lost", "Manual control lost", "NAV_RCL_ACT", nav_rcl_act, "Manual control regained"),
    Rule("gcs_connection_lost", "Data link lost", "NAV_DLL_ACT", nav_dll_act, "Data link regained"),
    Rule("offboard_lost", "Offboard signal lost", "COM_OBL_RC_ACT", com_obl_rc_act, "Offboard signal regained"),
    Rule("geofence_breached", "Geofence breached", "GF_ACTION", gf_action, "Geofence: back inside"),
    Rule("battery_low", "Low battery level, return advised", "COM_LOW_BAT_ACT", _low_battery("low")),
    Rule("battery_critical", "Critical battery level, land now", "COM_LOW_BAT_ACT", _low_battery("critical")),
    Rule("battery_emergency", "Emergency battery level, land immediately", "COM_LOW_BAT_ACT",
         _low_battery("emergency")),
    Rule("position_invalid", "GPS lost: no position", None,
         lambda _: Decision(Action.DESCEND, Clear.WHEN_CLEARS, Takeover.NEVER), "GPS regained"),
    Rule("attitude_invalid", "IMU failure: no attitude", None,
         lambda _: Decision(Action.TERMINATE, Clear.NEVER, Takeover.NEVER)),
)
CONDITIONS = frozenset(r.condition for r in POLICY)


@dataclass(slots=True)
class _Active:
    rule: Rule
    decision: Decision
    failing: bool = True


@dataclass(frozen=True, slots=True)
class Selection:
    """The outcome of one update: the action to fly, why, and what to announce ((severity, text))."""

    action: Action
    cause: str
    notices: tuple[tuple[str, str], ...] = ()
    takeover_allowed: bool = True


@dataclass
class Failsafe:
    """The arbitration machinery: active actions, the selected one, the operator's takeover."""

    active: dict[str, _Active] = field(default_factory=dict)
    action: Action = Action.NONE
    cause: str = ""
    user_takeover: bool = False

    def update(self, failing: Mapping[str, str], values: Mapping[str, float], *, armed: bool, mode_changed: bool,
               user_mode: Mode) -> Selection:
        """One step: ``failing`` maps each failing condition to its detail text ('' for the rule's cause).

        ``mode_changed``: someone other than the failsafe changed the mode since the last update;
        ``user_mode``: the mode the operator wants (PX4's user intended mode)."""
        notices: list[tuple[str, str]] = []
        if mode_changed or not armed:
            for name, old in list(self.active.items()):
                if not old.failing and old.decision.clear is Clear.ON_MODE_CHANGE_OR_DISARM:
                    del self.active[name]
        fresh: list[str] = []
        for rule in POLICY:
            name = rule.condition
            act = self.active.get(name)
            if name in failing:
                decision = rule.decide(int(values[rule.param]) if rule.param else 0)
                if act is None:
                    self.active[name] = _Active(rule, decision)
                    fresh.append(name)
                    if decision.action >= Action.HOLD:
                        self.user_takeover = False  # a new real failsafe ends the operator's takeover
                else:
                    if not act.failing:
                        fresh.append(name)
                    act.decision = Decision(decision.action, act.decision.clear, act.decision.takeover)
                    act.failing = True
            elif act is not None and act.failing:
                if rule.regained:
                    notices.append(("info", rule.regained))
                if act.decision.clear is Clear.WHEN_CLEARS:
                    del self.active[name]
                else:
                    act.failing = False
        if not self.active:
            self.user_takeover = False
        action, cause, allowed = self._select(armed, user_mode, mode_changed, failing)
        changed = action is not self.action
        for name in fresh:
            rule = self.active[name].rule
            text = failing[name] or rule.cause
            if changed and cause == name and action > Action.WARN:
                notices.append(("critical", f"{text}: switching to {ACTION_NAMES[action]}"))
                changed = False
            else:
                notices.append(("warning", text))
        if changed and action > Action.WARN:
            notices.append(("critical", f"Failsafe: switching to {ACTION_NAMES[action]}"))
        elif changed and self.action > Action.WARN and self.user_takeover:
            notices.append(("info", "Failsafe: operator took over"))
        self.action, self.cause = action, cause
        return Selection(action, cause, tuple(notices), allowed)

    def _select(self, armed: bool, user_mode: Mode, mode_changed: bool,
                failing: Mapping[str, str]) -> tuple[Action, str, bool]:
        if self.action is Action.TERMINATE:  # termination never clears
            return Action.TERMINATE, self.cause, False
        if not armed:
            return Action.NONE, "", True
        action, cause, takeover = Action.NONE, "", Takeover.ALWAYS
        for name, act in self.active.items():
            if act.decision.action is Action.NONE:
                continue
            takeover = max(takeover, act.decision.takeover)
            if act.decision.action > action:
                action, cause = act.decision.action, name
        allowed = takeover is Takeover.ALWAYS
        if mode_changed and self.action > Action.WARN and allowed:
            self.user_takeover = True
        if self.user_takeover and allowed and action in _TAKEOVER_ACTIONS:
            return Action.WARN, cause, allowed
        # PX4's UX rules: already landing, no Return; already returning, no new Return
        if action is Action.RTL and user_mode in (Mode.LAND, Mode.RTL):
            return Action.WARN, cause, allowed
        return action, cause, allowed

    def reset(self) -> None:
        """Forget everything (reboot)."""
        self.active.clear()
        self.action, self.cause, self.user_takeover = Action.NONE, "", False
