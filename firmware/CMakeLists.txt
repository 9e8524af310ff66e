# firmware/: portable core (host build for tests and fuzzing) and the ATmega328P cross-build.
