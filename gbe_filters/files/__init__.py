"""Files in and out: safe reads of inputs (:mod:`.fileio`) and atomic writes of outputs (:mod:`.atomic`)."""
