"""The blimp: identified plant model, system identification, simulator, actuator mapping."""
