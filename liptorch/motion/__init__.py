"""Motion: posture sets, the PCA motion model, input coefficient sequences and ARKit to ICT."""
