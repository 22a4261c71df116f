"""Scenario schema: pydantic models, unknown keys rejected, frozen; and its YAML I/O.

Units: positions in m, velocities in m/s, times in s, rates in Hz, angles in rad. Robots are
numbered 1..N in every field of a scenario.
"""

from zenfdi.scenario.base import PLANAR, Strict, Vector
from zenfdi.scenario.faults import (
    ACTUATOR_FAULT_TYPES,
    ACTUATOR_FAULTS,
    MEASUREMENT_FAULT_TYPES,
    MEASUREMENT_FAULTS,
    MESSAGE_FAULT_TYPES,
    MESSAGE_FAULTS,
    ActuatorFault,
    AdditiveFault,
    BiasedYFault,
    EffectivenessFault,
    Fault,
    FaultWindow,
    FrozenPoseFault,
    FrozenYFault,
    IntermittentFault,
    MeasurementFault,
    MessageFault,
    PoseBiasFault,
    RampFault,
    SilentFault,
    StopFault,
)
from zenfdi.scenario.impairments import BurstLoss, Jitter, LinkDown, LinkOverride, LinkSettings, Network, Partition
from zenfdi.scenario.io import (
    load_scenario,
    parse_yaml,
    read_yaml,
    scenario_from_dict,
    scenario_from_yaml,
    scenario_to_yaml,
    set_dotted,
)
from zenfdi.scenario.model import (
    Agents,
    Centroid,
    CircleFormation,
    ConstantCentroid,
    Emulator,
    ExplicitPositions,
    Formation,
    Graph,
    LineFormation,
    OffsetFormation,
    Placement,
    Plant,
    Robots,
    Scenario,
    SinusoidCentroid,
    Task,
    Thresholds,
    TrapezoidCentroid,
    UniformBox,
    WaypointCentroid,
)

__all__ = [
    "ACTUATOR_FAULTS", "ACTUATOR_FAULT_TYPES", "MEASUREMENT_FAULTS", "MEASUREMENT_FAULT_TYPES", "MESSAGE_FAULTS",
    "MESSAGE_FAULT_TYPES", "PLANAR", "ActuatorFault", "AdditiveFault", "Agents",
    "BiasedYFault", "BurstLoss", "Centroid", "CircleFormation", "ConstantCentroid", "EffectivenessFault", "Emulator",
    "ExplicitPositions", "Fault", "FaultWindow", "Formation", "FrozenPoseFault", "FrozenYFault", "Graph",
    "IntermittentFault", "Jitter", "LineFormation", "LinkDown", "LinkOverride", "LinkSettings", "MeasurementFault",
    "MessageFault", "Network", "OffsetFormation", "Partition", "Placement", "Plant", "PoseBiasFault", "RampFault",
    "Robots", "Scenario", "SilentFault", "SinusoidCentroid", "StopFault", "Strict", "Task", "Thresholds",
    "TrapezoidCentroid", "UniformBox", "Vector", "WaypointCentroid", "load_scenario", "parse_yaml", "read_yaml",
    "scenario_from_dict", "scenario_from_yaml", "scenario_to_yaml", "set_dotted",
]
