# TD7 (Fujimoto et al. 2023). Its published hyper-parameters are the defaults of TD7Config in policies/td7.py
# (256-wide networks, batch 256, Adam 3e-4, exploration 0.1, target noise 0.2 clipped 0.5, policy delay 2,
# target refresh every 250 updates, 25k random steps, LAP alpha 0.4 / min priority 1), each field with its
# type and one line of doc. Keys set here or in <env>.yaml override them.
{}
