# A WGS84 position: degrees, altitude in metres (meaning set by the user of the type).
float64 latitude
float64 longitude
float64 altitude
