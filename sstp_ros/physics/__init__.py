"""ROS-free physics: structure, restoring forces, actuator, ground motion, integrators.

One model of each physical thing, shared by the PS emulator node, the NS integrator node,
the offline simulator and the tests.
"""
