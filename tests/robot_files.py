"""Shared by the tests: the robot files that ship with them, by paths built from this
file's location (so the suite runs from any folder)."""

import os

MODELS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "models")
#: a 5-joint MJCF arm with a slide (RRPRR), site "tool"
ARM5 = os.path.join(MODELS, "arm5.xml")
#: a 6-joint URDF arm
ARM6 = os.path.join(MODELS, "arm6.urdf")
