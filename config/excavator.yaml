# excavator_ros: the single source of every number of the virtual excavator.
#
# SI units everywhere (m, kg, s, N, Pa, rad). Frames follow REP-103: base_link has x forward, z up; the arm
# moves in the x-z plane and every joint turns about base_link's -y axis, so a positive joint angle lifts
# the link (counter-clockwise seen from +y looking... i.e. the paper's sense: x toward z).
# Planar points are written [x, z] in the frame named beside them.
#
# The URDF (urdf/excavator.urdf) is GENERATED from this file (`excavator urdf --out urdf/excavator.urdf`);
# a test fails when the two disagree. Edit numbers here, never in the URDF.
#
# Table 1 of the paper gives lengths, masses and inertias about the centre of mass. Everything else is a
# choice for a mining front shovel of this size (about 100 t front end, 5.6 m^3 bucket) and says why.
schema_version: 1

gravity_m_s2: 9.80665            # standard gravity

base:
  # Boom foot pin A in base_link (base_link origin: ground level under the slew centre).
  # 1.2 m ahead of the slew axis and 3.2 m up is typical of 100-120 t class front shovels.
  boom_foot_xz_m: [1.2, 3.2]

links:
  # length_m: pin to pin (boom A-B, stick B-C); bucket: pin C to the cutting edge (Table 1, footnote 1).
  # inertia_yy_kg_m2: about the centre of mass, about the joint axis (Table 1). The two out-of-plane moments
  # do not enter planar dynamics; they are set so the inertia is physical (triangle inequality) for
  # Pinocchio and MuJoCo: i_xx = 0.1 i_yy (slender), i_zz = i_yy.
  # com_xz_m: centre of mass in the link frame (x along the pin line). Not in the paper: the boom is a bent
  # box girder whose mass sits slightly above its pin line near mid-length; the stick is near mid-length;
  # the bucket's mass (shell, lip, teeth, linkage lugs) sits about half-way to the lip and above it.
  boom:
    length_m: 7.682
    mass_kg: 36420.0
    inertia_yy_kg_m2: 1.850e5
    com_xz_m: [3.60, 0.35]
  stick:
    length_m: 5.334
    mass_kg: 21310.0
    inertia_yy_kg_m2: 4.810e4
    com_xz_m: [2.20, 0.15]
  bucket:
    length_m: 3.950
    mass_kg: 40800.0
    inertia_yy_kg_m2: 4.567e4
    com_xz_m: [1.90, 0.60]

joints:
  # Joint angles as in the paper: theta1 boom from base_link x, theta2 stick relative to boom,
  # theta3 bucket relative to stick. Limits enclose every cylinder stroke with a small margin (about
  # 0.05 rad): the cylinders, not the pins, are the real end stops (docs/model_notes/cylinder_design.py
  # prints the stroke-allowed ranges; a test checks the enclosure). The stroke-allowed ranges are about
  # boom 0.10..1.07, stick -2.75..-0.69, bucket 0.21..2.19 rad; the stick stays on the theta2 < 0 branch.
  # velocity_rad_s / effort_N_m are URDF limits, sized for the dig (peak joint rates of about 0.3 rad/s).
  boom_joint:   {lower_rad: 0.05, upper_rad: 1.12, velocity_rad_s: 1.0, effort_N_m: 3.0e7}
  stick_joint:  {lower_rad: -2.80, upper_rad: -0.62, velocity_rad_s: 1.5, effort_N_m: 1.5e7}
  bucket_joint: {lower_rad: 0.15, upper_rad: 2.25, velocity_rad_s: 2.0, effort_N_m: 1.0e7}

cylinders:
  # Each cylinder acts between a mount on one body ("from") and a mount on another ("to"), as in the paper:
  # boom cylinder base -> boom (eq. 13), stick cylinder boom -> stick (eq. 14), bucket cylinder boom -> bucket
  # (eq. 15: a shovel whose bucket cylinders sit on the boom). Mounts are [x, z] in the named body's frame
  # (base = base_link). Force is positive when the cylinder pushes (extends).
  # count: identical cylinders in parallel (the force reported is their sum); bore/rod: per cylinder.
  # Strokes: retracted/extended pin-to-pin lengths; extended/retracted <= 1.9 as for real telescoping rams.
  # Design rules (checked by docs/model_notes/cylinder_design.py and the tests): along the three digging
  # paths every cylinder stays >= 5 % of its stroke from both ends and its moment arm |dc_i/dtheta_i| is
  # >= 0.4 m; no dead centre (sign change of dc_i/dtheta_i) anywhere inside the joint limits and strokes.
  boom_cylinder:
    # From the upper-structure front, below and ahead of the boom foot, to the boom underside at 3.2 m.
    from: {body: base, xz_m: [2.50, 1.20]}
    to:   {body: boom, xz_m: [3.20, -0.60]}
    min_length_m: 2.60
    max_length_m: 4.60
    bore_m: 0.40
    rod_m: 0.28
    count: 2
  stick_cylinder:
    # From the boom top at 3 m to a 1.2 m lever behind the stick pin B: extending swings the stick down
    # and in (theta2 decreases), moment arm up to 1.2 m.
    from: {body: boom, xz_m: [3.00, 0.70]}
    to:   {body: stick, xz_m: [-1.20, 0.00]}
    min_length_m: 3.75
    max_length_m: 5.80
    bore_m: 0.36
    rod_m: 0.25
    count: 1
  bucket_cylinder:
    # From a bracket on the boom nose (0.2 m beyond pin B, 1.3 m above the pin line) along the stick to the
    # bucket lugs 1.2 m ahead of pin C and 0.5 m above its pin line. Mounting near B keeps the length almost
    # independent of the stick angle (dc3/dtheta2 small), so one stroke serves the whole stick range
    # without a dead centre; extending dumps the bucket (theta3 decreases).
    from: {body: boom, xz_m: [7.90, 1.30]}
    to:   {body: bucket, xz_m: [1.20, 0.50]}
    min_length_m: 5.60
    max_length_m: 7.00
    bore_m: 0.30
    rod_m: 0.20
    count: 2

bucket:
  capacity_m3: 5.625             # Table 1
  width_m: 4.8                   # Table 2, b
  # theta_b: angle from the bucket x-axis (pin C -> cutting edge) to the bucket's bottom plane, measured
  # in the joint sense. The bottom plate leaves the lip about 25 deg below the pin line.
  bottom_angle_rad: -0.436
  # Where the weight of the material held acts, in the bucket frame (centroid of the heaped bowl).
  payload_centroid_xz_m: [2.0, 0.8]

material:
  density_kg_m3: 1800.0          # loose blasted rock/gravel in the bucket (swell included)

soil:
  # Alekseeva resistance, eq. (4). "table2" is the paper's Table 2 taken literally in SI:
  # k_s in Pa, epsilon in N/m^3 (the paper's kg/(m^2 s^2)), N in N. On the three paper paths it peaks at only 0.35-0.45 kN (almost all filling term).
  active: table2
  sets:
    table2:
      k_p: 1.005                 # -
      k_s_Pa: 5.5
      mu: 0.1                    # -
      N_N: 1.0
      epsilon_N_m3: 55.0
    # Table 2 read with k_s, N and epsilon in kilo-units (kPa, kN, kN/m^3): resistance of order 100 kN,
    # comparable with the material weight; for users who consider the printed table a unit slip.
    table2_kilo:
      k_p: 1.005
      k_s_Pa: 5.5e3
      mu: 0.1
      N_N: 1.0e3
      epsilon_N_m3: 5.5e4

muck_pile:
  # The 50 deg face of section 3.1. Its toe lies on the ground (z = 0) ahead of the machine.
  toe_xz_m: [11.0, 0.0]
  face_angle_rad: 0.872665       # 50 deg
  bench_height_m: 6.0
  # A point is in the pile when it lies more than this behind the face (trajectories.FaceFrame.depth). The
  # paper paths start and end exactly on the face; a tip recomputed from cylinder lengths lands ~1e-15 m
  # either side, and without a tolerance eq. (4)'s friction term k_p mu N would switch on by round-off.
  # 1 nm: far above round-off, far below any cut that matters (eq. 4's cutting term is linear in depth).
  contact_tolerance_m: 1.0e-9

digging:
  standard_duration_s: 7.5       # section 3.1
  study_durations_s: [5.0, 7.5, 10.0]
  standard_profile: medium       # the path of Figures 7-10
  sample_rate_hz: 1000.0         # rate of the path handed to inverse kinematics
  # Upper bounds on one run, so a typo fails with one clear message instead of exhausting memory.
  # max_duration_s: a dig pass lasts seconds (the studies use 5-10 s), so a path longer than 10 minutes is a
  # typo; the simulator's soak tests run many runs, not one long one.
  # max_samples: a 600 s run at sample_rate_hz is 600 001 samples; the offline run needs about 1.6 kB per
  # sample at its peak (tracemalloc), so 1e6 samples bound one run to under 2 GB. It also caps an absurd
  # rate_hz (a sweep or a node parameter) at any duration.
  max_duration_s: 600.0
  max_samples: 1000000
  # Each path leaves the face at its toe, runs under the face with depth d(s) = D sin(pi s / L) along the
  # face coordinate s in [0, L], and comes back out on the face. D follows from the full bucket:
  # b * (2 D L / pi) = capacity. deep is short and deep, shallow long and shallow, medium between.
  # The bucket angle (theta1+theta2+theta3) turns linearly along the path from pitch_start to pitch_end:
  # the bucket curls as it fills.
  profiles:
    deep:    {face_length_m: 3.0, pitch_start_rad: -0.35, pitch_end_rad: 0.61}
    medium:  {face_length_m: 4.5, pitch_start_rad: -0.35, pitch_end_rad: 0.61}
    shallow: {face_length_m: 6.5, pitch_start_rad: -0.35, pitch_end_rad: 0.61}
