//! Sans-IO codec and client state machine for the P2OS robot-server protocol (Pioneer robots)
