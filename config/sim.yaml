# Parameters of the `sim` node (atom_previz). These are the defaults; override with
#   ros2 run atom_previz sim --ros-args -p real_time_factor:=0.5
#   python -m atom_previz sim SCENE --real-time-factor 0.5
# or a copy of this file: --ros-args --params-file my_sim.yaml. See docs/node.md.
/**:
  ros__parameters:
    scene: paper_4_6_nonrigid_strings  # a scene file or a packaged scene's name (read-only)
    integrator: ""          # euler | symplectic_euler | velocity_verlet | rk4; "" = the scene's (read-only)
    dt: 0.0                 # integration step in scene time units; 0 = the scene's (read-only)
    real_time_factor: 1.0   # simulation seconds per wall second; 0 = as fast as possible
    publish_rate: 30.0      # Hz of wall time for ~/markers and ~/cloud
    frame_id: world         # frame of every published header
    markers: true           # publish ~/markers
    cloud: true             # publish ~/cloud
    bonds: false            # add a LINE_LIST of bonds (ns "_bonds") to ~/markers
    command_timeout: 0.5    # simulation seconds a force command holds; 0 = until replaced
    max_force: 100.0        # force and torque magnitudes are clamped to this; 0 = no clamp
    paused: false           # start paused / pause (also the ~/pause service)
    strict: false           # a pass-through (or a deep overlap at the start) faults the node, as a blow-up does
    record: ""              # bag directory to record into (rosbag2, MCAP); "" = no recording (read-only)
    record_rate: 30.0       # Hz of simulation time at which states are recorded (read-only)
    threads: 0              # numba threads a batch of steps may use; 0 = numba's default, every core (read-only)
    foxglove_port: 8765     # Foxglove WebSocket server (ws://foxglove_host:port); 0 = no server (read-only)
    foxglove_host: 127.0.0.1  # the address it binds; another one lets anyone who reaches it push the atoms (read-only)
