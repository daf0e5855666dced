"""Simulator nodes of preimpact-bridge (bridge/PROTOCOL.md): the simulator side of the lock-step protocol.

- `protocol`: layout string, schema hash, binary state/command codecs, control messages;
- `zconfig`: the zenoh configuration both sides load;
- `node`: the physics-independent protocol engine (`Plant`, `Node`), the run log and the common CLI;
- `mujoco_node`, `replay_node`: the runnable nodes (`python -m preimpact_nodes.<node>`).
"""
