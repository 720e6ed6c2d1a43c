# A GeoPoint with a header.
std_msgs/Header header
geographic_msgs/GeoPoint position
