# Supervisor -> agents, on /etoc/plan (transient local, published once): the scenario
# resolved into numbers (etoc_plant_sim/plan.py), so an agent needs only its id.
# Format name, e.g. "etoc-plan/1".
string format
# The plan as JSON.
string plan
