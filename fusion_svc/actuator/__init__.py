"""Actuator: command pipe → watchdog → valve mapping and limits → backend (sim plant | myRIO)."""
