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

from mjfault.synthesis.hydraulic_smo import (  # noqa: E402
    HydraulicSMODesign,
    check_printed_smo,
    design_hydraulic_smo,
)
from mjfault.synthesis.hydraulic_uio import (  # noqa: E402
    HydraulicUIODesign,
    augmented_descriptor,
    design_hydraulic_uio,
)

__all__ += [
    "HydraulicSMODesign",
    "check_printed_smo",
    "design_hydraulic_smo",
    "HydraulicUIODesign",
    "augmented_descriptor",
    "design_hydraulic_uio",
]
