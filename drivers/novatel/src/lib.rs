//! Sans-IO demultiplexer and decoders for NovAtel OEM3/OEM4+ logs and NMEA on one port
