# LCM message types: filled in by the lcmtypes work (see docs/channels.md).
