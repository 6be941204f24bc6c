"""PX4's failsafe state machine without MAVLink: the policy as a table, the arbitration apart from it.

*Policy* (:data:`POLICY`): one :class:`Rule` per condition: what the condition is called, the
parameter that selects its action and how that parameter's PX4 values map onto an
:class:`Action` with its clear condition and whether the operator may take over
(``src/modules/commander/failsafe/failsafe.cpp``: ``fromNavDllOrRclActParam``, ``fromGfActParam``,
``fromBatteryWarningActParam``, ``fromOffboardLossActParam``), and the modes in which the condition
is ignored (COM_RCL_EXCEPT, COM_DLL_EXCEPT: ``isFailsafeIgnored``).

*Machinery* (:class:`Failsafe`, PX4's ``framework.cpp``): each update takes the set of failing
conditions; a newly failing condition adds its action, a cleared one removes it (at once, or only
after a mode change or disarm, or never, as its clear condition says); the most severe action
wins (:class:`Action` is ordered as PX4's ``FailsafeBase::Action``); each condition is announced
once when it fails and once when it is regained, and the selected action once when it changes. An
operator mode change during a failsafe is a *takeover* (the action drops to a warning) unless an
active action forbids it (Terminate, Disarm, an invalid position), as PX4's ``userTakeoverAllowed``.
A new action whose takeover is ``AUTO`` starts the COM_FAIL_ACT_T delay: Hold first, then the
action, so that the operator can take over by a mode change. What was failing at arming (a battery
level, a manual control that never came) does not act until it gets worse or comes back (PX4's
``updateArmingState``). Nothing here knows the vehicle: the autopilot evaluates the conditions and
applies the action.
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
_DELAYABLE = (Action.FALLBACK_POSCTL, Action.FALLBACK_ALTCTL, Action.FALLBACK_STAB, Action.RTL, Action.LAND,
              Action.DESCEND)  # PX4: all but None, Warn, Hold, Disarm, Terminate wait in Hold for COM_FAIL_ACT_T
_NO_HOLD = ("position_invalid", "attitude_invalid")  # while failing, Hold cannot run: no delay (clearDelayIfNeeded)
_MIN_DELAY_S = 0.1  # COM_FAIL_ACT_T at or below this: no delay (PX4)
# COM_RCL_EXCEPT / COM_DLL_EXCEPT bits per user mode (PX4 LinkLossExceptionBits: 0 Mission, 1 Hold and the other
# auto modes, 2 Offboard; bits 3 External and 4 Altitude cruise name modes this vehicle does not have)
_EXCEPTION_BIT = {Mode.MISSION: 1, Mode.HOLD: 2, Mode.TAKEOFF: 2, Mode.LAND: 2, Mode.RTL: 2, Mode.ORBIT: 2,
                  Mode.FOLLOW_ME: 2, Mode.OFFBOARD: 4}


class Clear(enum.Enum):
    """When an action goes away once its condition has cleared (PX4 ClearCondition; OnDisarm unused)."""

    WHEN_CLEARS = "when the condition clears"
    ON_MODE_CHANGE_OR_DISARM = "on a mode change or disarm"
    NEVER = "never (reboot)"


class Takeover(enum.IntEnum):
    """May the operator take over by a mode change? Ordered as PX4's UserTakeoverAllowed (most restrictive last).

    PX4's Always and AlwaysModeSwitchOnly are one ALWAYS here (no RC sticks to take over with). AUTO
    (PX4's default) starts the COM_FAIL_ACT_T delay when the action is added, then becomes ALWAYS."""

    ALWAYS = 0
    AUTO = 1
    NEVER = 2


@dataclass(frozen=True, slots=True)
class Decision:
    action: Action
    clear: Clear = Clear.WHEN_CLEARS
    takeover: Takeover = Takeover.AUTO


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
    A mode fallback: the operator may always take over (no delay of its own), and it clears when setpoints
    come back."""
    action = {0: Action.FALLBACK_POSCTL, 1: Action.FALLBACK_ALTCTL, 2: Action.FALLBACK_STAB, 3: Action.RTL,
              4: Action.LAND, 5: Action.HOLD, 6: Action.TERMINATE, 7: Action.DISARM}.get(value,
                                                                                      Action.FALLBACK_POSCTL)
    if action is Action.TERMINATE:
        return Decision(action, Clear.NEVER, Takeover.NEVER)
    return Decision(action, takeover=Takeover.ALWAYS)


def gf_action(value: int) -> Decision:
    """GF_ACTION: 0 none, 1 warning, 2 Hold, 3 Return, 4 Terminate, 5 Land (undefined: warning)."""
    return {0: Decision(Action.NONE),
            2: Decision(Action.HOLD, Clear.ON_MODE_CHANGE_OR_DISARM, Takeover.ALWAYS),  # the user can escape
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
    exceptions: str | None = None  # the bitmask parameter of user modes in which the condition is ignored
    ignored_in: tuple[Mode, ...] = ()  # user modes in which it is always ignored
    battery_level: int = 0  # 1 low, 2 critical, 3 emergency: acts only if worse than at arming


POLICY: tuple[Rule, ...] = (
    Rule("manual_control_lost", "Manual control lost", "NAV_RCL_ACT", nav_rcl_act, "Manual control regained",
         exceptions="COM_RCL_EXCEPT"),
    Rule("gcs_connection_lost", "Data link lost", "NAV_DLL_ACT", nav_dll_act, "Data link regained",
         exceptions="COM_DLL_EXCEPT", ignored_in=(Mode.LAND,)),  # PX4 ignores the link while landing
    Rule("offboard_lost", "Offboard signal lost", "COM_OBL_RC_ACT", com_obl_rc_act, "Offboard signal regained"),
    Rule("geofence_breached", "Geofence breached", "GF_ACTION", gf_action, "Geofence: back inside"),
    Rule("battery_low", "Low battery level, return advised", "COM_LOW_BAT_ACT", _low_battery("low"),
         battery_level=1),
    Rule("battery_critical", "Critical battery level, land now", "COM_LOW_BAT_ACT", _low_battery("critical"),
         battery_level=2),
    Rule("battery_emergency", "Emergency battery level, land immediately", "COM_LOW_BAT_ACT",
         _low_battery("emergency"), battery_level=3),
    Rule("position_invalid", "GPS lost: no position", None,
         lambda _: Decision(Action.DESCEND, Clear.WHEN_CLEARS, Takeover.NEVER), "GPS regained"),
    Rule("attitude_invalid", "IMU failure: no attitude", None,
         lambda _: Decision(Action.TERMINATE, Clear.NEVER, Takeover.NEVER)),
)
CONDITIONS = frozenset(r.condition for r in POLICY)
_BATTERY_LEVEL = {r.condition: r.battery_level for r in POLICY if r.battery_level}
_RC_LOST = frozenset({"manual_control_lost"})


def ignored(rule: Rule, user_mode: Mode, values: Mapping[str, float]) -> bool:
    """Is ``rule``'s condition ignored in ``user_mode`` (its fixed modes, or its exception bitmask)?"""
    if user_mode in rule.ignored_in:
        return True
    return rule.exceptions is not None and bool(int(values[rule.exceptions]) & _EXCEPTION_BIT.get(user_mode, 0))


@dataclass(slots=True)
class _Active:
    rule: Rule
    decision: Decision
    text: str
    failing: bool = True


@dataclass(frozen=True, slots=True)
class Selection:
    """The outcome of one update: the action to fly, why, and what to announce ((severity, text)).

    ``delayed``: the action the Hold stands for while the COM_FAIL_ACT_T delay runs (else NONE)."""

    action: Action
    cause: str
    notices: tuple[tuple[str, str], ...] = ()
    takeover_allowed: bool = True
    delayed: Action = Action.NONE


@dataclass
class Failsafe:
    """The arbitration machinery: active actions, the selected one, the operator's takeover, the Hold delay."""

    active: dict[str, _Active] = field(default_factory=dict)
    action: Action = Action.NONE
    delayed: Action = Action.NONE
    cause: str = ""
    user_takeover: bool = False
    delay_s: float = 0.0  # the Hold delay left (s); it counts down whether or not an action waits on it
    _start_delay_s: float = 0.0  # what the next delay starts from: shrinks while used, regrows at 1/4 speed
    _configured_s: float | None = None  # COM_FAIL_ACT_T as last seen
    _last_t_s: float | None = None
    _armed: bool = False
    _battery_at_arming: int = 0  # the battery level (1..3) already reached when the vehicle armed
    _rc_lost_at_arming: bool = False  # no manual control when the vehicle armed: optional until it comes

    def update(self, failing: Mapping[str, str], values: Mapping[str, float], *, t_s: float, armed: bool,
               mode_changed: bool, user_mode: Mode) -> Selection:
        """One step at simulated time ``t_s``: ``failing`` maps each failing condition to its detail text ('' for
        the rule's cause).

        ``mode_changed``: someone other than the failsafe changed the mode since the last update;
        ``user_mode``: the mode the operator wants (PX4's user intended mode)."""
        dt = 0.0 if self._last_t_s is None else max(0.0, t_s - self._last_t_s)
        self._last_t_s = t_s
        configured = values["COM_FAIL_ACT_T"]
        if configured != self._configured_s:  # PX4's updateParams
            self._configured_s = self._start_delay_s = configured
        failing, unseen = self._at_arming(failing, armed)
        notices: list[tuple[str, str]] = []
        if mode_changed or not armed or self.user_takeover:
            for name, old in list(self.active.items()):
                if not old.failing and old.decision.clear is Clear.ON_MODE_CHANGE_OR_DISARM:
                    del self.active[name]
        self.delay_s = max(0.0, self.delay_s - dt)
        fresh = self._check(failing, unseen, values, user_mode, notices)
        if not self.active:
            self.user_takeover = False
        if self.action > Action.HOLD or self.user_takeover or any(c in failing for c in _NO_HOLD):
            self.delay_s = 0.0  # already acting, taken over, or Hold cannot run: no (more) delay
        action, delayed, cause, allowed = self._select(armed, user_mode, mode_changed)
        self._update_start_delay(dt, delayed is not Action.NONE)
        self._announce(action, delayed, cause, fresh, notices)
        self.action, self.delayed, self.cause = action, delayed, cause
        return Selection(action, cause, tuple(notices), allowed, delayed)

    def _at_arming(self, failing: Mapping[str, str], armed: bool) -> tuple[Mapping[str, str], frozenset[str]]:
        """Set aside what was already failing at arming (PX4's updateArmingState): (failing, not looked at).

        A manual control lost at arming is not looked at until it comes back; a battery level reached at
        arming only warns (in :meth:`_check`)."""
        if "manual_control_lost" not in failing:
            self._rc_lost_at_arming = False
        elif not self._armed or not armed:  # arming now, or disarmed: lost at arming
            self._rc_lost_at_arming = True
        if armed and not self._armed:
            self._battery_at_arming = max((_BATTERY_LEVEL.get(c, 0) for c in failing), default=0)
        self._armed = armed
        if self._rc_lost_at_arming:
            return {c: text for c, text in failing.items() if c != "manual_control_lost"}, _RC_LOST
        return failing, frozenset()

    def _check(self, failing: Mapping[str, str], unseen: frozenset[str], values: Mapping[str, float],
               user_mode: Mode, notices: list[tuple[str, str]]) -> list[str]:
        """Add the actions of newly failing conditions, remove cleared ones; the newly failing names.

        A condition not looked at (``unseen``, or ignored in this mode) counts as cleared, but is not
        announced as regained: it has not come back (PX4 does not check it)."""
        fresh: list[str] = []
        for rule in POLICY:
            name = rule.condition
            act = self.active.get(name)
            skipped = name in unseen or ignored(rule, user_mode, values)
            if name in failing and not skipped:
                worse = rule.battery_level > self._battery_at_arming or not rule.battery_level
                decision = rule.decide(int(values[rule.param]) if rule.param and worse else 0)
                text = failing[name] or rule.cause
                if act is None:
                    self.active[name] = _Active(rule, self._added(decision), text)
                    fresh.append(name)
                    if decision.action >= Action.HOLD:
                        self.user_takeover = False  # a new real failsafe ends the operator's takeover
                else:
                    if not act.failing:
                        fresh.append(name)
                    act.decision = Decision(decision.action, act.decision.clear, act.decision.takeover)
                    act.failing, act.text = True, text
            elif act is not None and act.failing:
                if rule.regained and not skipped:
                    notices.append(("info", rule.regained))
                if act.decision.clear is Clear.WHEN_CLEARS:
                    del self.active[name]
                else:
                    act.failing = False
        return fresh

    def _added(self, decision: Decision) -> Decision:
        """A new action: an AUTO takeover starts the COM_FAIL_ACT_T delay (if none runs) and becomes ALWAYS."""
        if decision.takeover is not Takeover.AUTO:
            return decision
        if (self._configured_s or 0.0) > _MIN_DELAY_S and decision.action > Action.WARN and self.delay_s == 0.0:
            self.delay_s = self._start_delay_s
        return Decision(decision.action, decision.clear, Takeover.ALWAYS)

    def _update_start_delay(self, dt: float, delay_active: bool) -> None:
        """A condition that keeps toggling still gets acted on: the delay shrinks while used, regrows slowly."""
        configured = self._configured_s or 0.0
        if delay_active:
            self._start_delay_s = max(0.0, self._start_delay_s - dt)
        else:
            self._start_delay_s = min(configured, self._start_delay_s + dt / 4)

    def _select(self, armed: bool, user_mode: Mode, mode_changed: bool) -> tuple[Action, Action, str, bool]:
        """(action, delayed action, cause, takeover allowed), as PX4's getSelectedAction."""
        if self.action is Action.TERMINATE:  # termination never clears
            return Action.TERMINATE, Action.NONE, self.cause, False
        if not armed:
            return Action.NONE, Action.NONE, "", True
        action, cause, takeover = Action.NONE, "", Takeover.ALWAYS
        for name, act in self.active.items():
            if act.decision.action is Action.NONE:
                continue
            takeover = max(takeover, act.decision.takeover)
            if act.decision.action > action:
                action, cause = act.decision.action, name
        allowed = takeover is Takeover.ALWAYS
        delayed = Action.NONE
        if self.delay_s > 0.0 and not self.user_takeover and allowed and action in _DELAYABLE:
            delayed, action = action, Action.HOLD  # the operator has COM_FAIL_ACT_T to take over
        if mode_changed and self.action > Action.WARN and allowed:
            self.user_takeover = True
        if self.user_takeover and allowed and action in _TAKEOVER_ACTIONS:
            return Action.WARN, Action.NONE, cause, allowed
        # PX4's UX rules: already landing, no Return; already returning, no new Return
        if Action.RTL in (action, delayed) and user_mode in (Mode.LAND, Mode.RTL):
            return Action.WARN, Action.NONE, cause, allowed
        return action, delayed, cause, allowed

    def _announce(self, action: Action, delayed: Action, cause: str, fresh: list[str],
                  notices: list[tuple[str, str]]) -> None:
        """Each fresh condition once; the action when it changes, said with its cause (PX4's notifyUser)."""
        changed = (action, delayed) != (self.action, self.delayed)
        what = (f"switching to {ACTION_NAMES[delayed]} in {int(self.delay_s + 0.5)} seconds" if delayed
                else f"switching to {ACTION_NAMES.get(action, '')}")
        for name in fresh:
            text = self.active[name].text
            if changed and cause == name and action > Action.WARN:
                notices.append(("critical", f"{text}: {what}"))
                changed = False
            else:
                notices.append(("warning", text))
        if changed and action > Action.WARN:
            act = self.active.get(cause)
            notices.append(("critical", f"{act.text if act else 'Failsafe'}: {what}"))
        elif changed and self.action > Action.WARN and self.user_takeover:
            notices.append(("info", "Failsafe: operator took over"))

    def reset(self) -> None:
        """Forget everything (reboot)."""
        self.active.clear()
        self.action, self.delayed, self.cause, self.user_takeover = Action.NONE, Action.NONE, "", False
        self.delay_s, self._configured_s, self._last_t_s = 0.0, None, None
        self._armed, self._battery_at_arming, self._rc_lost_at_arming = False, 0, False
