"""Terrain server: loads a GeoTIFF DEM in any CRS (or generates the built-in karst terrain), the search area and zones from GeoJSON, and serves elevation, prior and height queries."""
