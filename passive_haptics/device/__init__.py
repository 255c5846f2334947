"""Device models shared by the simulated device and the CAN device emulator: arm dynamics, brakes, sensors, operator."""
