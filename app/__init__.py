"""subcal's front ends: the REST service (``api``, ``main``), the CLI (``cli``), operator pages and
reports (``web``), persistence (``db``), jobs (``jobs``), the use cases both front ends call
(``services``), cross-cutting service code (``core``) and the Python client (``client``).

Imports point one way: ``app -> factors -> kinematics`` (docs/architecture.md)."""
