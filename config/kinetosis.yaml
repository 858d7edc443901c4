# Parameters of the kinetosis_ros nodes (every tunable, with its default).
#   ros2 run kinetosis_ros plant_sim --ros-args --params-file config/kinetosis.yaml
#   kinetosis graph --duration 60 --params-file config/kinetosis.yaml
# Units and meaning: docs/ros.md.  `kinetosis graph` sets the mode-dependent ones itself
# (lockstep, use_sim_time, duration_s, seed, preset, queue depths, recorder output).
plant_sim:
  ros__parameters:
    rate_hz: 100.0             # sample rate, Hz
    duration_s: 0.0            # simulated duration, s (0 = until stopped)
    lockstep: false            # true: publish /clock, wait for each control input
    seed: 1                    # turbulence seed (same realisation as `kinetosis study`)
    turbulence: medium         # none | light | medium | heavy (CETI stand-in levels)
    turbulence_scale: 1.0      # factor on the CETI gains
    initial_state: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # u v w p q r phi theta psi
    qos_depth: 1000
    lockstep_timeout_s: 30.0   # wall s without control input before giving up
acah_controller:
  ros__parameters:
    preset: new                # ads33 | new | aggressive
    rate_hz: 100.0             # the odometry rate the law is discretised for, Hz
    kp: [.nan, .nan, .nan, .nan]   # [heave, roll, pitch, yaw] overrides; NaN = preset
    ki: [.nan, .nan, .nan, .nan]
    kd: [.nan, .nan, .nan, .nan]
    qos_depth: 1000
kinetosis_estimator:
  ros__parameters:
    input: imu                 # imu | odometry (Odometry + AccelStamped)
    input_qos: sensor_data     # sensor_data (best effort) | reliable
    output_qos: reliable       # reliable | sensor_data (best effort: less CPU per sample)
    models: [nonlinear, linear]  # the paper's models; add in1 for IN1's MSI (kinetosis/msi/in1)
    sample_rate_hz: 0.0        # nominal input rate, Hz (0 = median of the first intervals)
    max_gap_s: 1.0             # longest gap bridged by holding the last sample, s
    max_batch: 256             # most IMU messages per wake-up, run as one batch (1 = one by one)
    batch_size: 1              # fewest samples per model call
    publish_every: 1           # publish outputs for every n-th sample
    fmss_warn: 5.0             # diagnostics WARN at or above this FMSS
    fmss_error: 10.0           # diagnostics ERROR at or above this FMSS
    diagnostics_period_s: 1.0
    qos_depth: 1000
    executor: auto             # auto (events unless use_sim_time) | events | single_threaded
    cpu_affinity: ""           # CPUs for all its threads, taskset form ("1", "2-3"); "" = as started
    busy_poll: false           # true: never block waiting for input (a CPU at 100 %; with cpu_affinity)
    thread_priority: 0         # 1-99: its spinning thread under SCHED_FIFO (needs CAP_SYS_NICE / ulimit -r); 0 = normal
    cabin_file: ""             # cabin YAML (e.g. config/cabin.yaml): every seat too; "" = none
    seat_period_s: 0.1         # with a cabin or in1: seat/IN1 outputs every this many s of input stamps
recorder:
  ros__parameters:
    topics: ['']               # empty = every topic (except `exclude`)
    exclude: '^/(rosout|parameter_events)$'
    stamp_source: receive      # receive (node clock, like rosbag2) | header
    compression: none          # none | zstd (MCAP chunk compression)
    chunk_bytes: 262144
    flush_period_s: 0.5        # data at risk if the recorder is killed
    discovery_period_s: 0.5
    qos_depth: 1000
foxglove_view:
  ros__parameters:
    host: 127.0.0.1            # 0.0.0.0 serves the flight-test network (anyone on it can watch)
    port: 8765                 # foxglove.sdk.v1 (Foxglove app)
    compat_port: 0             # foxglove.websocket.v1 (Lichtblick); 0 = port + 1, -1 = none
    topics: ['']               # empty = every graph topic
    backlog: 1024              # messages queued per client before the oldest is dropped
    qos_depth: 100
    diagnostics_period_s: 1.0
    executor: auto
    cpu_affinity: ""           # as for the estimator
    busy_poll: false           # as for the estimator
    thread_priority: 0         # as for the estimator
