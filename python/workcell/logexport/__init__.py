"""workcell.logexport: a log in the formats other tools read — one module per format, each a
function from an LCM log (decoded with the types it carries, workcell.logfile) to files.

    mcap.export_mcap(log, out)        MCAP: the raw layer (bytes as logged, .lcm schemas) and the
                                      viewable layer (JSON and Foxglove's well-known schemas)
    mcap.import_mcap(mcap, out)       the LCM log back from the raw layer, byte for byte
    tables.export_npz(log, out)       one array per channel and field, times in seconds
    tables.export_csv(log, folder)    one table per channel
    lerobot.export_lerobot(logs, out) a demonstration set as a LeRobot (v3) dataset

Every export reads the log as untrusted input: a damaged log is exported up to the damage, which
the error names.
"""
