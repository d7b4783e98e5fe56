"""ros: the nodes (thin: the work is in the ROS-free core).

Importing this package (every node's entry point does, before numpy loads) limits OpenBLAS to one
thread unless the user chose otherwise: the nodes' small matrix operations (48 × 48 ``expm`` / ``eig``
of the camshaft chain at a new speed bin) took 3.1–3.2 ms with OpenBLAS's default threads against
1.3–1.4 ms with one, beside two CPU burners on this 2-core machine (docs/benchmarks.md §7k), where
several node processes share the cores anyway.
"""

import os as _os

_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
