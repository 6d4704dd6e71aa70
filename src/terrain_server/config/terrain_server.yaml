# Defaults of the terrain_server node (ROS 2 params file).
terrain_server:
  ros__parameters:
    dem_path: ""              # GeoTIFF DEM in any CRS; "" = built-in karst terrain
    scenario_path: ""         # scenario GeoJSON; "" = config/default_scenario.geojson (the paper's zones A, B, C)
    resolution: 5.0           # [m] working grid cell size (0.5 to 100)
    margin: 150.0             # [m] grid margin around the flight area (0 to 5000)
    seed: 0                   # built-in terrain seed (0 to 2^62)
    builtin_relief: 400.0     # [m] relief of the built-in terrain (10 to 3000)
    max_missing_fraction: 0.05  # largest share of the flight area a DEM may lack (0 to 1)
