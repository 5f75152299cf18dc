"""Container: any set of twolink nodes in one process under one executor, the way a
component container runs components (``ros2 run twolink_bringup container``).

    container --nodes driver_bridge,controller,trajectory_generator,plant --ros-args ...

Each node stays its own rclpy node (own name, parameters, services and logger) and its own
executable; composed, the nodes share one executor and one process, and a message between
them is handed over in the process (:mod:`twolink_ros.intra_process`), while DDS carries
every topic to readers in other processes. The ROS arguments (namespace, parameter file, ``-p``)
apply to every node, which is safe because each node declares only its own sections.
A bad node list or parameter: one line and exit status 2.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from twolink_core import interfaces
from twolink_ros.process import EXIT_BAD_PARAMETER
from twolink_ros.process import run_nodes


def node_class(name: str):
    """The class of node ``name`` from :data:`twolink_core.interfaces.NODES`."""
    module, cls = interfaces.NODES[name][2].split(':')
    return getattr(importlib.import_module(module), cls)


def parse_nodes(text: str) -> list[str]:
    """``a,b,c`` -> node names, each known and named once (ValueError otherwise)."""
    names = [n.strip() for n in text.split(',') if n.strip()]
    if not names:
        raise ValueError('--nodes: no node named')
    for name in names:
        if name not in interfaces.NODES:
            raise ValueError(f'--nodes: unknown node {name!r} (known: '
                             + ', '.join(interfaces.NODES) + ')')
    if len(set(names)) != len(names):
        raise ValueError(f'--nodes: a node named twice in {text!r}')
    return names


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    own = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    parser = argparse.ArgumentParser(prog='container', description=__doc__.splitlines()[0])
    parser.add_argument('--nodes', required=True,
                        help='comma-separated node names: ' + ', '.join(interfaces.NODES))
    try:
        names = parse_nodes(parser.parse_args(own).nodes)
    except ValueError as err:
        sys.stderr.write(f'container: {err}\n')
        return EXIT_BAD_PARAMETER
    return run_nodes([node_class(name) for name in names], args=argv)


if __name__ == '__main__':
    raise SystemExit(main())
