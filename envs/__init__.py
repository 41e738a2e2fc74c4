"""hacx_envs: goal navigation domains in dm_control suite style."""
