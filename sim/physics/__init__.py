"""The simulated world's physics, pure numerics: the walls and raycasts (``world``), the
airframe's aerodynamics (``aero``), the vehicle's rigid-body dynamics (``vehicle``) and the
sensors' noise models (``sensor_models``). It imports nothing of the simulator but
``sim.interfaces``, the seam to whoever flies the vehicle."""
