"""The paper's design workflow as tools that work on bags (README, "The design workflow").

excite (``excitation``) -> identify (``identify``) -> synthesise the SMC (``synthesis``) ->
reduce it to the FANUC PDF form and lower its gains (``reduction``); closed-loop frequency
responses (``frequency_response``); the commands (``cli``). Pure numpy/scipy except where a
command runs the graph.
"""
