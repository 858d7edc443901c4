# A small example cabin for `kinetosis score BAG --cabin examples/cabin_two_rows.yaml` (and
# `kinetosis study --cabin`, the estimator's cabin_file): base_link (x forward, y left, z up),
# metres, origin at the centre of gravity. Copy it and put in your own seats and the position
# of your IMU; config/cabin.yaml is the full default Lynx cabin with its assumptions.
frame_id: base_link
imu_position_m: [0.0, 0.0, 0.0]      # where the IMU sits; its data are moved to every seat
seats:
  - {name: pilot,     position_m: [2.10, -0.45, 0.15]}
  - {name: rear_left, position_m: [-0.45, 0.60, 0.15]}
