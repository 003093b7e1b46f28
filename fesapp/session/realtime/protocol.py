"""The protocol between the application and its real-time process: a closed set of typed
messages, all in this file (like python-can's bus interface: a reader of one file knows every
message and who sends it).

Application -> real-time process:
- `Request(seq, operation)`: one of the OPERATIONS below (a device, rig or inspection
  operation), answered by `Reply(seq, value, error)`; the worker dispatches by the operation's
  type through one table and refuses any other with a `ProtocolError`;
- `RunTrial(seq, plan, faults)`: answered by `TrialDone` when the trial has ended, stimulation
  off;
- `EStop`, `Heartbeat`: handled at once by the process's listener thread, never queued behind a
  trial;
- `Shutdown(seq)`: answered by `Reply` once the devices are closed.

Real-time process -> application: `Ready` (once, at start), `Reply`, `TrialDone`.

Live samples do not travel here: the process writes them into a shared-memory table
(`live_table.LiveTable`) that it never waits on, so an application that stops reading cannot
delay the loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypeAlias

from drivers.base import ChannelStimulation

if TYPE_CHECKING:
    from fesapp.control.multijoint.arm import CoupledArm
    from fesapp.control.patient import SimulatedPatient
    from fesapp.session.faults import FaultSpec
    from fesapp.session.rigs.local import MockArmSettings
    from fesapp.session.trial.loop import TrialResult
    from fesapp.session.trial.plan import Stepper, TrialPlan

# The application sends a heartbeat every HEARTBEAT_S; after HEARTBEAT_TIMEOUT_S without any
# message the process stops stimulation by itself (the device's own watchdog needs 1.2 s).
HEARTBEAT_S = 0.05
HEARTBEAT_TIMEOUT_S = 0.5
LISTEN_POLL_S = 0.002  # how often the listener looks at the clock while nothing arrives

BEAT_POLL_S = 0.1  # the listener wakes at least this often (its sign of life)


@dataclass(frozen=True)
class RigSpec:
    """What the real-time process opens: the mock world or the clinic's devices."""

    kind: str  # "mock" | "bench" | "hardware"
    # mock and bench: the virtual arm's patient (a multi-joint mock: the CoupledArm)
    patient: SimulatedPatient | CoupledArm | None = None
    arm_settings: MockArmSettings | None = None  # mock and bench
    # mock: the emulated devices and the arm in their own process (fesapp.session.world.process);
    # False: in the real-time process itself, as threads (the old design, for comparison)
    mock_world: bool = True
    serial_url: str | None = None
    can_interface: str = "socketcan"
    can_channel: str = "can0"
    node_id: int = 1
    device: str = "rehastim2"  # the stimulator (fesapp.session.rigs.devices)
    priority: bool = True  # ask for real-time scheduling and locked memory
    wire_log: str | None = None  # mock: write the emulator's received frames here at exit
    # A multi-joint mock (issue 25): the joints in order, joint j on arm_settings.channels[j],
    # read as one JointSensors; empty: the single-joint rig.
    joints: tuple[str, ...] = ()
    sensors: tuple[str, ...] = ()  # joint j's sensor, "encoder" or "imu"; empty: encoders


@dataclass(frozen=True)
class Ready:
    notice: str  # one line: what priority and memory locking the OS granted
    grant: dict[str, Any]
    description: dict[str, Any]
    pid: int


# --- the operations of a Request ------------------------------------------------------------
# The stimulator's (drivers.base.Stimulator), in the process:
@dataclass(frozen=True)
class Connect:
    timeout_s: float


@dataclass(frozen=True)
class Configure:
    channels: tuple[int, ...]
    frequency_hz: float


@dataclass(frozen=True)
class Update:
    stimulation: tuple[ChannelStimulation, ...]


@dataclass(frozen=True)
class Stop:
    pass


@dataclass(frozen=True)
class Service:
    pass


# The angle sensor's (drivers.base.AngleSensor):
@dataclass(frozen=True)
class StartSensor:
    period_s: float


@dataclass(frozen=True)
class LatestAngle:
    """Answered with an AngleSample, or None when none has arrived."""


# The rig's:
@dataclass(frozen=True)
class StartWorld:
    period_s: float


@dataclass(frozen=True)
class RecoverDevices:
    """The re-arm's device recovery; also clears an e-stop left pending between trials."""

    channels: tuple[int, ...]
    frequency_hz: float


@dataclass(frozen=True)
class ImuJoints:
    """Answered with (joint, zeroed) of every joint whose angle comes from two IMUs."""


@dataclass(frozen=True)
class ZeroRestPose:
    """The IMU joints' rest-pose zeroing (`LocalRig.zero_rest_pose`): answered with (joint,
    RestPose) per IMU joint; a RestPoseError or a sensor fault comes back as the error."""

    duration_s: float
    period_s: float


@dataclass(frozen=True)
class DeviceIdentities:
    """Answered with what the drivers read at connect (`rigs.devices.rig_identities`)."""


# Looking at the process (tests and `fesapp bench`):
@dataclass(frozen=True)
class Wire:
    """Mock rigs: the frames the emulated device received since `since` (time, command,
    pulse widths); None when the device is not emulated."""

    since: float = 0.0


@dataclass(frozen=True)
class ArmAngles:
    """Mock world rigs: the arm's truth, (time, every joint's angle [rad]) of each of its ticks
    since `since`; None when the arm is not in a mock world."""

    since: float = 0.0


@dataclass(frozen=True)
class Stimulating:
    """Mock rigs: whether the emulated device delivers pulses (None: a real device)."""


@dataclass(frozen=True)
class UpdatesSent:
    """The stimulator driver's count of updates sent so far."""


@dataclass(frozen=True)
class StimulatorFigures:
    """`fesapp bench realtime`: what the stimulator driver and its emulator saw."""

    updates_per_s: float


@dataclass(frozen=True)
class ProbeReport:
    """`fesapp bench realtime`: the loop probe's findings (None when the probe is off)."""


Operation: TypeAlias = (
    Connect
    | Configure
    | Update
    | Stop
    | Service
    | StartSensor
    | LatestAngle
    | StartWorld
    | RecoverDevices
    | ImuJoints
    | ZeroRestPose
    | DeviceIdentities
    | Wire
    | ArmAngles
    | Stimulating
    | UpdatesSent
    | StimulatorFigures
    | ProbeReport
)
OPERATIONS: tuple[type, ...] = (
    Connect,
    Configure,
    Update,
    Stop,
    Service,
    StartSensor,
    LatestAngle,
    StartWorld,
    RecoverDevices,
    ImuJoints,
    ZeroRestPose,
    DeviceIdentities,
    Wire,
    ArmAngles,
    Stimulating,
    UpdatesSent,
    StimulatorFigures,
    ProbeReport,
)


# --- the messages -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Request:
    seq: int
    operation: Operation


@dataclass(frozen=True)
class Reply:
    seq: int
    value: Any = None  # the operation's answer (its type is the operation's, see above)
    error: BaseException | None = None


@dataclass(frozen=True)
class RunTrial:
    seq: int
    plan: TrialPlan  # the input plan (stepper), map, supervisor and the trial's numbers
    faults: tuple[FaultSpec, ...] = ()  # this trial's injections, made in the process


@dataclass(frozen=True)
class TrialDone:
    seq: int
    result: TrialResult | None  # None with an error: the trial could not be set up
    stepper: Stepper | None  # the input plan's state after the trial (a ramp's findings)
    error: BaseException | None = None


@dataclass(frozen=True)
class EStop:
    kind: str = "estop"
    detail: str = "e-stop pressed"
    sent_at: float = 0.0  # time.monotonic() in the application (same clock in both processes)


@dataclass(frozen=True)
class Heartbeat:
    pass


@dataclass(frozen=True)
class Shutdown:
    seq: int


class ProtocolError(Exception):
    """A message the real-time process does not know (not one of this file's)."""


@dataclass
class RemoteError(Exception):
    """An exception of the real-time process that could not cross the boundary as itself."""

    type_name: str
    message: str
    kind: str = "device"
    extra: dict = field(default_factory=dict)

    def __str__(self) -> str:
        return f"{self.type_name}: {self.message}"
