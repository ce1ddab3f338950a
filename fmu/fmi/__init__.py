"""FMI: the model specs, their C build into FMI 2.0 / 3.0 FMUs for each platform, and the runtime that loads and steps an FMU."""
