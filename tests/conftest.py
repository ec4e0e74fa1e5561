"""Test-suite defaults: the NMPC controllers use their uncompiled NLP functions.

Compiling them (the library's default, cached on disk) takes seconds per problem on a cold cache,
as on a fresh CI machine; only ``tests/test_nmpc_compiled.py`` exercises the compiled path and
its cache, in a temporary directory.
"""

import os

os.environ.setdefault("CORRIDOR_NMPC_COMPILE", "0")
