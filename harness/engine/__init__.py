"""The co-simulation engine: FMU instances (`fmu`), the master that steps them
(`master`), the system as data and its rules (`system`), results and metrics
(`results`), files written atomically (`files`).

It knows nothing of scenarios, studies or file formats: it imports only the model
package (`semiactive`, for the ISO 2631 weightings of the metrics), fmpy, numpy and the
standard library.
"""
