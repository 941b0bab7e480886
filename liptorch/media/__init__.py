"""Media: the frames file, face/lip composition, rendering, video writing and stimuli."""
