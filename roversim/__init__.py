"""roversim: a headless imitation of the Udacity "Search and Sample Return" Unity rover simulator.

It provides the world (ground truth map + height field, ``roversim.world``), a ray-marching camera
renderer that produces frames like the Unity RecordCam (``roversim.camera``), rover dynamics,
the Socket.IO wire protocol and a simulator server, so the autopilot can be tested without Unity.
Submodules are imported explicitly (``from roversim.world import World``); importing the
package only registers the Gymnasium environment ``roversim/Rover-v0`` (``roversim.gym_env``).
"""


def _register_gymnasium_envs() -> None:
    """Register ``roversim/Rover-v0`` (``roversim.gym_env.RoverEnv``) with Gymnasium, if installed."""
    try:
        import gymnasium
    except ImportError:  # the simulator itself does not need it
        return
    if "roversim/Rover-v0" not in gymnasium.registry:
        gymnasium.register(id="roversim/Rover-v0", entry_point="roversim.gym_env:RoverEnv")


_register_gymnasium_envs()
