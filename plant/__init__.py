"""The world: arena and terrain, rover motion (pymunk), rocker-bogie, IR sensors, fitness."""
