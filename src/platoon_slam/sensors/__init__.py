"""From raw sensor records to geometry: tilt sweeps to levelled 3D clouds, horizontal slices."""
