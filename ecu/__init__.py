"""The SbW virtual ECU: nominal model, sliding mode observer, fault reconstruction and monitor."""
