"""The stereo camera as its driver describes it, below everything that films or looks.

``calibration`` is the rig's calibration (the OpenCV FileStorage file and rectification),
``marker_model`` the marker the AUV camera looks for (the simulator draws it, perception finds
it), ``link`` how the driver's calibration travels on the bus (``sensor/stereo/calibration``),
as ROS's ``camera_info`` travels beside its images.
"""
