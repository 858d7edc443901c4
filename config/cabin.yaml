# The cabin of the Westland Lynx for kinetosis seat by seat (kinetosis score/study/report --cabin,
# kinetosis_estimator parameter cabin_file).  Positions: the seated occupant's head (vestibular
# organ), metres, ROS base_link (FLU: x forward, y left, z up) with its origin at the hover
# centre of gravity, where the plant model's states u v w are taken.
#
# ASSUMPTIONS (no Lynx station diagram is public; the numbers are an engineering estimate):
# - Cabin dimensions: 2.06 m long, 1.78 m wide, 1.42 m high (Lynx AH.1 cabin as quoted from
#   Jane's All the World's Aircraft in public summaries; not checked against the original).
# - Cockpit: two side-by-side crew seats ahead of the cabin, pilot on the right (British
#   practice), heads 0.45 m either side of the centre line.
# - The CG (base_link origin) sits on the main-rotor shaft axis above the rear third of the cabin;
#   the cabin runs from x = +1.3 m (cockpit seat backs) to x = -0.76 m (rear bulkhead), the
#   crew heads are at x = +2.1 m.
# - Three cabin rows, one seat each side 0.3 m in from the wall (y = +-0.6 m): behind the crew
#   (x = +1.0 m), mid-cabin (x = +0.3 m) and the outboard places of the rear bench
#   (x = -0.45 m).
# - Every head 0.15 m above the CG (floor about 1.1 m below the CG, seat cushion 0.4 m above the
#   floor, vestibular organ 0.85 m above the cushion).
# - The IMU: at the CG, where the simulator (plant_sim) puts its ideal IMU.  For flight data,
#   set imu_position_m to the installed IMU's position (its data are then moved to every seat).
frame_id: base_link
imu_position_m: [0.0, 0.0, 0.0]
seats:
  - {name: pilot,      position_m: [2.10, -0.45, 0.15]}
  - {name: copilot,    position_m: [2.10,  0.45, 0.15]}
  - {name: row1_left,  position_m: [1.00,  0.60, 0.15]}
  - {name: row1_right, position_m: [1.00, -0.60, 0.15]}
  - {name: row2_left,  position_m: [0.30,  0.60, 0.15]}
  - {name: row2_right, position_m: [0.30, -0.60, 0.15]}
  - {name: row3_left,  position_m: [-0.45, 0.60, 0.15]}
  - {name: row3_right, position_m: [-0.45, -0.60, 0.15]}
