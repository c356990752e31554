"""Agents: dynamics, actuators (faults, saturation), sensors and declarative signals."""

from fomas.agents.actuators import ActuatorFault, Saturation
from fomas.agents.models import Leaders, LinearAgents, double_integrator, longitudinal_vehicle
from fomas.agents.sensors import GPSSpoofing, SensorNoise
from fomas.agents.signals import Constant, Dist, Normal, Signal, Sinusoid, Step, Sum, Uniform

__all__ = [
    "ActuatorFault",
    "Constant",
    "Dist",
    "GPSSpoofing",
    "Leaders",
    "LinearAgents",
    "Normal",
    "Saturation",
    "SensorNoise",
    "Signal",
    "Sinusoid",
    "Step",
    "Sum",
    "Uniform",
    "double_integrator",
    "longitudinal_vehicle",
]
