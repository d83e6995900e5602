# State of the welding power source, published on change and at 10 Hz.
std_msgs/Header header
bool arc_on                   # true while the arc burns
bool fault                    # true while a fault blocks arc on
string reason                 # last refusal or fault reason, empty if none
