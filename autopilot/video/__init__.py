"""The vehicle's video stream, as PX4's Gazebo SITL camera gives QGroundControl: the left
camera in H.264 over RTP on UDP (``rtp_stream``), what the approach knows drawn on it
(``overlay``), and the frame listener and video control tying it to the camera task
(``video_task``). Loaded only with ``--world`` and video on; PyAV only once streaming.
"""
