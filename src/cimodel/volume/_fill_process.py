"""Fill a surface soup in a fresh process: ``_main(TASK, RESULT)``.

Started by :func:`cimodel.volume.mesher._fill_isolated` (through its ``_CHILD`` program, which
sets the bytecode handling before cimodel is imported; ``python -m
cimodel.volume._fill_process TASK RESULT`` also works, without that); reads the pickled task,
writes the pickled result (or the MeshingError raised), nothing else.
"""

import pickle
import sys


def _main(src: str, dst: str) -> int:
    from cimodel.errors import CimodelError
    from cimodel.volume.mesher import fill_volumes

    with open(src, "rb") as fh:
        task = pickle.load(fh)
    try:
        out = fill_volumes(task)
    except CimodelError as exc:
        out = exc
    with open(dst, "wb") as fh:
        pickle.dump(out, fh, protocol=pickle.HIGHEST_PROTOCOL)
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1], sys.argv[2]))
