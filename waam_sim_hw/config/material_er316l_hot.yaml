# ER316L thin wall on a cell that sheds heat slowly (a small, insulated substrate and little loss on the wall faces): the temperature proxy rises about twice as fast over the first layers at constant input (+600 degC by layer 5 against +300 for material_er316l.yaml). Preset of waam_sim_hw.core.plant.ThinWallPlant; everything else as material_er316l.yaml.
# SI units, the unit is the suffix of each key (_m, _s, _w, _c = degC, ...).
# Load with waam_sim_hw.core.presets.load_preset(); unknown keys, wrong types and
# out-of-range values are rejected. Missing keys take the built-in defaults (the same values).

# --- path and numerics
length_m: 0.11                   # path length L of a layer [0.01, 2]
grid_spacing_m: 0.0005           # spacing of the s grid (maps, field) [0.0001, 0.005]
max_substep_s: 0.02              # largest internal integration step [0.001, 0.05]
idle_step_s: 4.0                 # largest integration step of idle() [0.1, 30]
loss_refresh_s: 0.1              # period of re-linearising radiation [0.005, 1]

# --- wire and deposit
wire_diameter_m: 0.0012          # filler wire diameter [0.0006, 0.003]
deposition_efficiency: 0.99      # melted wire that stays in the wall [0.8, 1]
rectangle_fill: 0.98             # dh * w / A: bead area counted by the rectangle dh x w [0.7, 1]
max_area_m2: 8.0e-05              # pool cross-section cap (torch at rest: overflow) [1e-06, 0.001]

# --- arc: Fronius CMT synergic line, 1.2 mm ER316L (about 2 kW at 3.8 m/min)
arc_power_ref_w: 2000.0          # arc power at the reference feed [100, 20000]
arc_power_exponent: 1.25         # P ~ v_W ** exponent along the line [0.5, 2.5]
arc_efficiency: 0.8              # fraction of arc power entering the wall [0.3, 1]
heat_source_sigma_m: 0.002       # SD of the gaussian arc heat flux [0.0002, 0.01]
ref_torch_speed_m_s: 0.0075      # reference (calibration) v_T [0.0001, 0.1]
ref_wire_feed_m_s: 0.0635        # reference (calibration) v_W [0.001, 0.5]

# --- material: AISI 316L, mean values over 20-1400 degC
density_kg_m3: 7900.0            # density of the alloy [1000, 25000]
specific_heat_j_kgk: 550.0       # mean specific heat [100, 2000]
conductivity_w_mk: 20.0          # mean thermal conductivity [1, 500]
emissivity: 0.6                  # surface emissivity of the hot top band [0, 1]

# --- thermal model of the wall
band_depth_m: 0.007              # depth of the lumped top band of the wall [0.001, 0.05]
band_width_m: 0.0052             # wall thickness used by the thermal model [0.001, 0.05]
band_htc_w_m2k: 15.0             # convection coefficient on the top band [0, 500]
side_htc_w_m2k: 8.0             # loss coefficient on the wall faces below the band (fin) [0, 500]
base_length_m: 0.004             # extra conduction length of the substrate spreading [0.0001, 0.1]
end_loss_reduction: 0.85         # fraction of the wall loss missing at ends [0, 0.95]
end_length_m: 0.025              # decay length of the end effect [0.0001, 0.1]
substrate_capacity_j_k: 60.0    # heat capacity of the substrate [1, 1e+06]
substrate_loss_w_k: 0.2          # substrate loss to table and air [0, 10000]
ambient_c: 25.0                  # ambient and initial temperature [-20, 60]
max_temperature_c: 2500.0        # cap of the band temperature (pool superheat) [1500, 3500]

# --- pool and bead (ref_pool_temperature_c calibrated: w = 5.2 mm mid-wall, layers 3-5 at u*)
pool_length_m: 0.004             # pool length: spatial lag of the deposit [0.0002, 0.05]
pool_time_constant_s: 0.8        # lag of the pool temperature [0.01, 10]
ref_width_m: 0.0052              # bead width at the reference state [0.001, 0.05]
ref_pool_temperature_c: 929.0    # pool temperature at the reference state [100, 3000]
width_area_exponent: 0.13        # w ~ A ** exponent [0, 1]
width_temperature_exponent: 0.6  # w ~ (T_pool - T_amb) ** exponent [0, 2]
min_width_m: 0.0015              # narrowest bead [0.0001, 0.01]
max_width_m: 0.02                # widest bead [0.005, 0.1]

# --- arc start (hump) and arc end (crater)
hot_start_gain: 0.15             # extra melt-off at arc on, relative [0, 3]
hot_start_time_s: 1.0            # decay time of the extra melt-off [0.01, 10]
ignition_area_m2: 1.1e-05        # pool cross-section formed at ignition [0, 0.0001]
ignition_superheat_c: 700.0      # pool temperature above the wall at ignition [0, 3000]
start_deposit_m3: 3.2e-09        # wire melted at arc on (stick-out), laid at the start [0, 1e-07]
start_deposit_length_m: 0.0025   # length over which the start deposit is laid [0.0001, 0.05]
crater_length_m: 0.005           # length of the arc-off crater [0, 0.05]
crater_depth: 0.5                # relative height loss at the arc-off point [0, 1]

# --- process noise (smooth AR(1) along s, multiplicative)
width_noise_std: 0.02            # relative SD of the width fluctuation [0, 0.5]
width_noise_length_m: 0.004      # correlation length along s [0.0001, 0.1]
melt_noise_std: 0.01             # relative SD of the melt-rate fluctuation [0, 0.5]
melt_noise_length_m: 0.006       # correlation length along s [0.0001, 0.1]

# --- thermal camera proxy (1 mm spot 8 mm behind the torch)
camera_offset_m: 0.008           # distance of the camera spot behind torch [0, 0.05]
camera_window_m: 0.001           # length of the averaged camera spot [0, 0.01]
