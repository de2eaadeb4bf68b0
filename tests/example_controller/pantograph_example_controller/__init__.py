"""An example controller plugin (README "Write your own controller")."""
