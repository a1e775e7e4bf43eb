# serialio: everything that crosses the process boundary as bytes, one library per job
# (docs/architecture.md has the layering map):
#   base      the project's error type, atomic output files and the neutral sample tables
#   link      the board link: protocol, decoder, raw archive, serial, USB, capture (no core)
#   formats   file formats: generic CSV, EuRoC, Kalibr, model.json, simulation specs, housekeeping
#   emulator  the simulated board and the archive playback
#   pipeline  the command pipelines that join them: inputs, sample grid, fuse, smooth, decode export
add_subdirectory(base)
add_subdirectory(link)
add_subdirectory(formats)
add_subdirectory(emulator)
add_subdirectory(pipeline)
