// A VRPN tracker server built from VRPN's own sources (vrpn_Connection, vrpn_Tracker_Server),
// for checking holospray against the real protocol implementation: three trackers (Robot,
// Bust, Head), each reporting a fixed pose (Z-up) about 360 times a second, for the ignored
// test lab::vrpns_own_server. VRPN's sources are not in this repository (nor reachable from
// CI), so it is run by hand, in a checkout of https://github.com/vrpn/vrpn (checked with
// 893c7496):
//
//   g++ -O1 -w -I. -Iquat -o holo_server HOLOSPRAY/tests/vrpn/holo_server.C vrpn_Connection.C \
//     vrpn_Tracker.C vrpn_BaseClass.C vrpn_Shared.C vrpn_Thread.C vrpn_FileConnection.C \
//     vrpn_Serial.C vrpn_EndpointContainer.C -x c quat/*.c -lpthread
//   HOLOSPRAY_VRPN_SERVER=$PWD/holo_server cargo test -p holospray --test it -- --ignored \
//     lab::vrpns_own_server
//
// Usage: holo_server PORT
#include "vrpn_Connection.h"
#include "vrpn_Tracker.h"
#include <stdio.h>
#include <stdlib.h>
int main(int argc, char **argv) {
    int port = argc > 1 ? atoi(argv[1]) : 3883;
    vrpn_Connection *c = vrpn_create_server_connection(port);
    vrpn_Tracker_Server robot("Robot", c), bust("Bust", c), head("Head", c);
    const vrpn_float64 p[3] = {0.1, -0.2, 1.3};
    const vrpn_float64 q[4] = {0.0, 0.0, 0.7071067811865476, 0.7071067811865476};
    const vrpn_float64 p2[3] = {0.0, 0.5, 1.0}, p3[3] = {-0.3, 1.0, 1.7};
    const vrpn_float64 id[4] = {0, 0, 0, 1};
    printf("ready %d\n", port);
    fflush(stdout);
    for (;;) {
        struct timeval now;
        vrpn_gettimeofday(&now, NULL);
        robot.report_pose(0, now, p, q);
        bust.report_pose(0, now, p2, id);
        head.report_pose(0, now, p3, id);
        robot.mainloop(); bust.mainloop(); head.mainloop();
        c->mainloop();
        vrpn_SleepMsecs(1000.0 / 360.0);
    }
}
