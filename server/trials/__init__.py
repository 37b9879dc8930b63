"""Human-judged sealed bands (the rig): trial by trial, an operator confirms each scene, a judge marks it."""
