"""LMI and structural designs: pure functions returning a ``Design`` (no cvxpy at run time)."""

from mjfault.synthesis.common import Design
from mjfault.synthesis.descriptor_smo import (
    DescriptorSMODesign,
    DescriptorSystem,
    TransformedSystem,
    descriptor_form,
    design_descriptor_smo,
    k_condition,
    transform_system,
)

__all__ = [
    "Design",
    "DescriptorSMODesign",
    "DescriptorSystem",
    "TransformedSystem",
    "descriptor_form",
    "design_descriptor_smo",
    "k_condition",
    "transform_system",
]
