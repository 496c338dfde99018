"""QP backends, one file each: PIQP's workspace and the stage-wise interior point."""
