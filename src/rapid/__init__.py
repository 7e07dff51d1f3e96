"""RAPID: robotic disassembly of full-size EV battery packs.

The package is organised as in docs/ARCHITECTURE (see the README): one description of the cell
(`rapid.cell`), the disassembly plan (`rapid.plan`), its store (`rapid.store`), kinematics, motion,
perception, devices, the digital twin, skills and the agent layer.
"""

__version__ = "0.1.0"
