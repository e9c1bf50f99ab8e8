"""Find node executables through the ament index, exactly where ``ros2 run`` looks.

``ros2 run <package> <executable>`` resolves ``<prefix>/lib/<package>/<executable>`` with the
package's prefix from the ament index (``AMENT_PREFIX_PATH``). The launcher starts nodes the same
way, so what it runs is what a ROS user runs.
"""

from __future__ import annotations

import os
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_prefix


class ExecutableNotFoundError(LookupError):
    """The package or its executable is not in any prefix of the ament index."""


def find_node_executable(package: str, executable: str) -> Path:
    """The installed executable ``executable`` of ROS package ``package``.

    Raises ``ExecutableNotFoundError`` with what is missing and what to do about it.
    """
    try:
        prefix = Path(get_package_prefix(package))
    except (PackageNotFoundError, OSError) as error:  # OSError: AMENT_PREFIX_PATH unset
        raise ExecutableNotFoundError(
            f"package {package!r} is not in the ament index "
            f"(AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH', '')!r}); "
            "run `make build` and `source install/setup.bash`"
        ) from error
    path = prefix / "lib" / package / executable
    if not path.is_file() or not os.access(path, os.X_OK):
        available = sorted(p.name for p in (prefix / "lib" / package).glob("*"))
        raise ExecutableNotFoundError(
            f"no executable {executable!r} in {path.parent} (found: {available or 'none'})"
        )
    return path
