"""afsmc_tools: the MCAP log analysis tool and the motor-driver bring-up CLI."""
