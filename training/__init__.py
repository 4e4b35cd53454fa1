"""Learning layer of warp_boxloco: PPO, mixture-of-experts policies, motion diffusion, evaluation."""
