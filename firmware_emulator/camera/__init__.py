"""The camera emulator: renders what a 20x bright-field camera would see of the bench."""
