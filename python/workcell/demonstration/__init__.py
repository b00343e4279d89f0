"""workcell.demonstration: scripted human demonstrations for RLTT (thesis ch. 5).

    scripts       the insertion and grinding scripts: time -> hand target, stiffness, phase
                  (transport-free, human-like variability from a seed)
    demonstrator  the process that plays a script on the emulated HDD (HDD_COMMAND, DEMO_PHASE)
    generate      the demonstration set: sim_bridge + demonstrator + the logger per demonstration,
                  checked logs and DIR/index.yaml (tools/workcell demonstrate)

docs/demonstration.md describes the scripts, the channels and the file layout.
"""
