"""The ALIV3 model: airframe, state layout, actuators, rotors, rigid body, plant, sensors,
battery, frames."""
