"""The CiA 402 drive profile's state machine (IEC 61800-7-201, CiA 402 part 2): the states a
drive reports in its statusword (6041h), the commands a controlword (6040h) gives, and the
transitions between them, numbered as the standard's table numbers them. The simulated drive
runs it (:mod:`shokunin.drivers.stepper_drive`); the bender driver reads states with it."""

from __future__ import annotations

from enum import Enum


class State(Enum):
    """A drive's state, with the statusword bits that show it: (mask, value)."""

    NOT_READY_TO_SWITCH_ON = (0x4F, 0x00)
    SWITCH_ON_DISABLED = (0x4F, 0x40)
    READY_TO_SWITCH_ON = (0x6F, 0x21)
    SWITCHED_ON = (0x6F, 0x23)
    OPERATION_ENABLED = (0x6F, 0x27)
    QUICK_STOP_ACTIVE = (0x6F, 0x07)
    FAULT_REACTION_ACTIVE = (0x4F, 0x0F)
    FAULT = (0x4F, 0x08)

    @property
    def bits(self) -> int:
        """The statusword's state bits (0–3, 5, 6) as this drive reports the state (bit 5, quick
        stop, reads 0 where the state's mask leaves it free)."""
        return self.value[1]

    @property
    def title(self) -> str:
        return self.name.replace("_", " ").lower()


def state_of(statusword: int) -> State:
    """The state a statusword shows; ValueError for a word that shows none."""
    for state in State:
        mask, value = state.value
        if statusword & mask == value:
            return state
    raise ValueError(f"statusword 0x{statusword:04X} shows no CiA 402 state")


# Statusword bits besides the state's (CiA 402 Table 30; 12 and 13 depend on the mode)
VOLTAGE_ENABLED = 1 << 4
REMOTE = 1 << 9
TARGET_REACHED = 1 << 10
SETPOINT_ACKNOWLEDGE = 1 << 12  # profile position: a new set-point was taken
HOMING_ATTAINED = 1 << 12  # homing: the home position was found
FOLLOWING_ERROR = 1 << 13  # profile position: the actual position lags the demand by more than 6065h
HOMING_ERROR = 1 << 13  # homing: it failed

# Controlword bits (CiA 402 Table 27)
SWITCH_ON, ENABLE_VOLTAGE, QUICK_STOP, ENABLE_OPERATION = 1 << 0, 1 << 1, 1 << 2, 1 << 3
NEW_SETPOINT = 1 << 4  # profile position: take 607Ah on this bit's rising edge; homing: start
RELATIVE = 1 << 6
FAULT_RESET = 1 << 7  # on its rising edge
HALT = 1 << 8

# The device control commands (CiA 402 Table 28): (mask, value) of the controlword's bits 0-3 and 7
SHUTDOWN = 0x0006
SWITCH_ON_COMMAND = 0x0007
ENABLE = 0x000F  # switch on + enable operation
DISABLE_VOLTAGE = 0x0000
QUICK_STOP_COMMAND = 0x0002
DISABLE_OPERATION = 0x0007

# Modes of operation (6060h)
PROFILE_POSITION = 1
HOMING = 6


def command(controlword: int) -> str:
    """The device control command a controlword gives (CiA 402 Table 28), by bits 0–3."""
    bits = controlword & 0x0F
    if not bits & ENABLE_VOLTAGE:
        return "disable voltage"
    if not bits & QUICK_STOP:
        return "quick stop"
    if not bits & SWITCH_ON:
        return "shutdown"
    if not bits & ENABLE_OPERATION:
        return "switch on"  # also "disable operation" from operation enabled
    return "enable operation"  # also "switch on + enable operation"


# (state, command) -> (next state, transition number) — the standard's transitions 2–12 and 16;
# 0, 1 (after power-on), 13, 14 (a fault) and 15 (fault reset) are not commanded this way.
TRANSITIONS: dict[tuple[State, str], tuple[State, int]] = {
    (State.SWITCH_ON_DISABLED, "shutdown"): (State.READY_TO_SWITCH_ON, 2),
    (State.READY_TO_SWITCH_ON, "switch on"): (State.SWITCHED_ON, 3),
    (State.READY_TO_SWITCH_ON, "enable operation"): (State.OPERATION_ENABLED, 3),  # 3 then 4 at once
    (State.SWITCHED_ON, "enable operation"): (State.OPERATION_ENABLED, 4),
    (State.OPERATION_ENABLED, "switch on"): (State.SWITCHED_ON, 5),
    (State.SWITCHED_ON, "shutdown"): (State.READY_TO_SWITCH_ON, 6),
    (State.READY_TO_SWITCH_ON, "quick stop"): (State.SWITCH_ON_DISABLED, 7),
    (State.READY_TO_SWITCH_ON, "disable voltage"): (State.SWITCH_ON_DISABLED, 7),
    (State.OPERATION_ENABLED, "shutdown"): (State.READY_TO_SWITCH_ON, 8),
    (State.OPERATION_ENABLED, "disable voltage"): (State.SWITCH_ON_DISABLED, 9),
    (State.SWITCHED_ON, "disable voltage"): (State.SWITCH_ON_DISABLED, 10),
    (State.SWITCHED_ON, "quick stop"): (State.SWITCH_ON_DISABLED, 10),
    (State.OPERATION_ENABLED, "quick stop"): (State.QUICK_STOP_ACTIVE, 11),
    (State.QUICK_STOP_ACTIVE, "disable voltage"): (State.SWITCH_ON_DISABLED, 12),
    (State.QUICK_STOP_ACTIVE, "enable operation"): (State.OPERATION_ENABLED, 16),
}


def transition(state: State, controlword: int, previous: int) -> tuple[State, int | None]:
    """The state after the drive in ``state`` reads ``controlword`` (``previous``: the word it
    read before, for the fault reset's rising edge), and the transition's number (None when the
    word changes nothing)."""
    if state == State.FAULT:
        if controlword & FAULT_RESET and not previous & FAULT_RESET:
            return State.SWITCH_ON_DISABLED, 15
        return state, None
    if state in (State.NOT_READY_TO_SWITCH_ON, State.FAULT_REACTION_ACTIVE):
        return state, None  # the drive leaves these by itself
    found = TRANSITIONS.get((state, command(controlword)))
    return found if found is not None else (state, None)
