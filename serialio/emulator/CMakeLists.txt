# emulator: the simulated board (core's simulator and fusion behind the link's protocol) and the
# playback of a board or an archive onto a pseudo-terminal.
find_package(fmt REQUIRED)

gyrofuse_library(emulator
  SOURCES
    src/emulator.cpp
    src/playback.cpp
  PUBLIC gyrofuse::core gyrofuse::link
  PRIVATE gyrofuse::formats fmt::fmt)
