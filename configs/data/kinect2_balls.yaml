# vlink synth: Kinect v2-style RGB-D frames of the paper's workspace (Fig. 7) with balls.
# Every key is optional (these are the defaults); override any with key.sub=value, e.g.
#   vlink synth --out data/balls frames=2000 noise.enabled=false balls.count_max=3
# Units: metres, degrees where the key says _deg, pixels where it says _px.

seed: 0                 # dataset seed; frame i draws all its randomness from rng([seed, i])
frames: 1000            # total frames over all splits (--frames sets it)
splits:                 # proportions of the frames per split (contiguous blocks, in this order;
                        # a sum other than 1 is taken as weights, with a note)
  train: 0.8
  val: 0.1
  test: 0.1

classes:                # ball classes = COCO categories (ids from 1, in this order)
  - {name: blue_ball, rgb: [0.05, 0.20, 0.85]}     # the paper's obstacle
  - {name: red_ball, rgb: [0.85, 0.08, 0.08]}      # goals
  - {name: yellow_ball, rgb: [0.95, 0.85, 0.10]}
  - {name: white_ball, rgb: [0.92, 0.92, 0.90]}

camera:                 # Kinect v2 depth camera; colour is rendered registered to it (same K)
  width: 512            # [px]
  height: 424           # [px]
  fx: 365.0             # focal lengths [px] (70.1 x 60.3 deg field of view)
  fy: 365.0
  cx: 255.5             # principal point in pixel-index coordinates (pixel centres at integers)
  cy: 211.5
  near: 0.4             # OpenGL clip planes [m]. EGL resolves depth to ~2^-16 of the buffer, a
                        # bias up to 0.05 mm at 2 m and 0.2 mm at 4.5 m with near=0.4 (error ~ z^2/near)
  far: 8.0
  renderer: auto        # auto (EGL plugin, else TinyRenderer) | egl | tiny

camera_pose:            # jitter of the Kinect round its nominal mount (data/workspace.py)
  eye_jitter_m: 0.08    # optical centre: uniform in a ball of this radius [m]
  target_jitter_m: 0.10 # the point looked at: uniform in a ball of this radius [m]
  roll_jitter_deg: 3.0  # roll about the optical axis: uniform in +-this [deg]

balls:                  # the balls (COCO objects): how many, how big, where
  count_min: 1          # balls per frame: uniform in [count_min, count_max]
  count_max: 6
  radius_min: 0.03      # radius [m]: uniform in [radius_min, radius_max] ...
  radius_max: 0.10
  radius_step: 0.0005   # ... rounded to this step [m] (each radius is one mesh in the renderer)
  in_air_fraction: 0.35 # probability a ball floats in the arm's reach instead of lying on the table
  reach_m: 0.80         # "in the air" = within this distance of the shoulder [m]
  color_jitter: 0.06    # std of a per-ball change of the class colour (RGB in 0..1)
  min_visible_pixels: 40  # balls with fewer visible pixels are marked iscrowd=1 (ignored by COCO eval)
  mesh_subdivisions: 3  # icosphere level (20*4^s faces); 3 fits a sphere from depth to 0.004 mm

distractors:            # boxes and cylinders on the table that are not balls
  count_min: 0
  count_max: 3
  size_min: 0.03        # edge length / diameter / height range [m]
  size_max: 0.15
  ball_colored_fraction: 0.3  # probability a distractor wears a ball class colour

arm:                    # the iiwa (pybullet_data kuka_iiwa/model.urdf) on its pedestal
  randomize: true       # random joint configuration each frame (it occludes balls)
  range_fraction: 0.6   # joints uniform in this fraction of their limits (never through the table)

appearance:             # domain randomisation of colours, textures and light
  texture_prob: 0.5     # probability the table / the floor gets a procedural texture
  shadow_prob: 0.7      # probability of cast shadows in a frame (both renderers: vlink sets
                        # the EGL plugin's own shadow switch, vlink.data.egl_shadows)
  light_strength_min: 0.6   # light colour scale, uniform in [min, max]
  light_strength_max: 1.2
  ambient_min: 0.4      # ambient coefficient, uniform in [min, max]
  ambient_max: 0.8
  rgb_noise_std: 2.0    # Gaussian colour noise (8-bit units); off with noise.enabled=false

noise:                  # Kinect v2 depth noise (data/kinect.py); enabled=false turns every part off
  enabled: true
  axial:                # sigma_z(z, theta) of Fankhauser et al. 2015, times scale
    enabled: true
    scale: 1.0
  lateral:              # each pixel reads a neighbour displaced by round(N(0, sigma_px))
    enabled: true
    sigma_px: 1.6
  flying_pixels:        # edge pixels mixed with the far side's depth
    enabled: true
    edge_threshold_m: 0.05  # a 4-neighbour this much farther or nearer makes an edge [m]
    prob: 0.5           # probability an edge pixel flies
  dropout:              # zeros where a Kinect returns nothing
    enabled: true
    min_range_m: 0.5
    max_range_m: 4.5
    max_incidence_deg: 80.0   # grazing surfaces beyond this incidence angle
    random_prob: 0.002        # random missing pixels
  quantization:         # depth rounded to steps, as a Kinect reports whole millimetres
    enabled: true
    step_m: 0.001       # depth resolution (the files store millimetres)
